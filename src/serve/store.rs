//! Recent plans, kept in memory up to a capacity (the oldest evicted first).

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::Mutex;

/// What is kept of a plan: its JSON response and, for arm plans, its CSV.
#[derive(Debug)]
pub struct StoredPlan {
    pub json: Vec<u8>,
    pub csv: Option<String>,
}

/// A bounded store, safe to share between requests.
#[derive(Debug)]
pub struct PlanStore {
    capacity: usize,
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    next: u64,
    order: VecDeque<String>,
    plans: HashMap<String, Arc<StoredPlan>>,
}

impl PlanStore {
    pub fn new(capacity: usize) -> PlanStore {
        PlanStore {
            capacity: capacity.max(1),
            inner: Mutex::new(Inner::default()),
        }
    }

    /// A fresh plan id.
    pub fn next_id(&self) -> String {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.next += 1;
        format!("plan-{:08}", inner.next)
    }

    /// Keeps `plan` under `id`, evicting the oldest beyond the capacity.
    pub fn insert(&self, id: String, plan: StoredPlan) {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.order.push_back(id.clone());
        inner.plans.insert(id, Arc::new(plan));
        while inner.order.len() > self.capacity {
            if let Some(old) = inner.order.pop_front() {
                inner.plans.remove(&old);
            }
        }
    }

    pub fn get(&self, id: &str) -> Option<Arc<StoredPlan>> {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.plans.get(id).cloned()
    }

    pub fn len(&self) -> usize {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.plans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_plan_is_evicted_beyond_the_capacity() {
        let store = PlanStore::new(2);
        let ids: Vec<String> = (0..3).map(|_| store.next_id()).collect();
        for id in &ids {
            store.insert(
                id.clone(),
                StoredPlan {
                    json: id.as_bytes().to_vec(),
                    csv: None,
                },
            );
        }
        assert!(store.get(&ids[0]).is_none());
        assert_eq!(store.get(&ids[2]).expect("kept").json, ids[2].as_bytes());
        assert_eq!(store.len(), 2);
    }
}
