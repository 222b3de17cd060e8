//! Recent plans, kept in memory up to a count and a byte budget (the oldest evicted first).

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::sync::Mutex;

use axum::body::Bytes;

use crate::robot::timing::JointTrajectory;

/// What is kept of a plan: its JSON response and, for arm plans, the joint trajectory its CSV
/// is written from when asked for (`trajectory.csv`, or `Accept: text/csv`) — not for every
/// plan: formatting the CSV's numbers took ~5 % of a loaded server's CPU for answers that were
/// almost never asked for. Shared bytes: a response body is the stored text itself, not a copy
/// (a 17 MB plan copied for every GET held an async worker for tens of milliseconds).
#[derive(Debug)]
pub struct StoredPlan {
    pub json: Bytes,
    pub trajectory: Option<Arc<JointTrajectory>>,
    /// The plan's planning time (s; its `metrics.plan_time_ms`), for answers that wrap the
    /// stored text (MoveIt's `planning_time`) without reading it back.
    pub plan_time_s: f64,
}

/// A bounded store, safe to share between requests.
#[derive(Debug)]
pub struct PlanStore {
    capacity: usize,
    max_bytes: usize,
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    next: u64,
    order: VecDeque<String>,
    plans: HashMap<String, Arc<StoredPlan>>,
    /// Sum of [`StoredPlan::bytes`] over `plans`.
    bytes: usize,
}

impl StoredPlan {
    /// What it holds in memory (its JSON text and its trajectory's arrays).
    pub fn bytes(&self) -> usize {
        self.json.len() + self.trajectory.as_deref().map_or(0, trajectory_bytes)
    }
}

/// The bytes a trajectory's arrays hold.
fn trajectory_bytes(t: &JointTrajectory) -> usize {
    use std::mem::size_of;
    let names: usize = t.joint_names.iter().map(String::len).sum();
    names
        + t.t_s.len() * size_of::<f64>()
        + (t.positions_rad.len() + t.velocities_rad_s.len() + t.accelerations_rad_s2.len())
            * size_of::<crate::robot::Joints>()
        + t.tcp_m.len() * size_of::<nalgebra::Point3<f64>>()
        + t.clearance_m.len() * size_of::<f64>()
}

impl PlanStore {
    /// A store of at most `capacity` plans and `max_bytes` of their text.
    pub fn new(capacity: usize, max_bytes: usize) -> PlanStore {
        PlanStore {
            capacity: capacity.max(1),
            max_bytes,
            inner: Mutex::new(Inner::default()),
        }
    }

    /// Bytes held now.
    pub fn bytes(&self) -> usize {
        let inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.bytes
    }

    /// A fresh plan id.
    pub fn next_id(&self) -> String {
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.next += 1;
        format!("plan-{:08}", inner.next)
    }

    /// Keeps `plan` under `id`, evicting the oldest beyond the count or the bytes; returns it
    /// (shared). A plan larger than the whole byte budget is returned but not kept.
    pub fn insert(&self, id: String, plan: StoredPlan) -> Arc<StoredPlan> {
        let plan = Arc::new(plan);
        let size = plan.bytes();
        if size > self.max_bytes {
            return plan;
        }
        let mut inner = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        inner.order.push_back(id.clone());
        inner.bytes += size;
        inner.plans.insert(id, plan.clone());
        while inner.order.len() > self.capacity || inner.bytes > self.max_bytes {
            let Some(old) = inner.order.pop_front() else {
                break;
            };
            if let Some(gone) = inner.plans.remove(&old) {
                inner.bytes -= gone.bytes();
            }
        }
        plan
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
        let store = PlanStore::new(2, 1 << 20);
        let ids: Vec<String> = (0..3).map(|_| store.next_id()).collect();
        for id in &ids {
            store.insert(
                id.clone(),
                StoredPlan {
                    json: Bytes::from(id.as_bytes().to_vec()),
                    trajectory: None,
                    plan_time_s: 0.0,
                },
            );
        }
        assert!(store.get(&ids[0]).is_none());
        assert_eq!(store.get(&ids[2]).expect("kept").json, ids[2].as_bytes());
        assert_eq!(store.len(), 2);
    }

    #[test]
    fn the_store_is_bounded_in_bytes_too() {
        let store = PlanStore::new(100, 700);
        // `n` bytes in all: JSON and a trajectory of one point (its arrays and a name).
        let point = JointTrajectory {
            joint_names: vec!["j1".to_owned()],
            t_s: vec![0.0],
            positions_rad: vec![crate::robot::Joints::zeros(1)],
            velocities_rad_s: vec![crate::robot::Joints::zeros(1)],
            accelerations_rad_s2: vec![crate::robot::Joints::zeros(1)],
            tcp_m: vec![nalgebra::Point3::origin()],
            clearance_m: vec![0.0],
        };
        let extra = trajectory_bytes(&point);
        assert_eq!(
            extra,
            2 + 8 + 3 * std::mem::size_of::<crate::robot::Joints>() + 24 + 8
        );
        let plan = |n: usize| StoredPlan {
            json: Bytes::from(vec![b'x'; n.saturating_sub(extra)]),
            trajectory: Some(Arc::new(point.clone())),
            plan_time_s: 0.0,
        };
        let ids: Vec<String> = (0..4).map(|_| store.next_id()).collect();
        for id in &ids {
            store.insert(id.clone(), plan(300));
        }
        assert_eq!(store.len(), 2, "two of 300 bytes fit in 700");
        assert_eq!(store.bytes(), 600);
        assert!(store.get(&ids[1]).is_none() && store.get(&ids[3]).is_some());
        // One larger than the whole budget is handed back but not kept, and evicts nothing.
        let big = store.next_id();
        let back = store.insert(big.clone(), plan(800));
        assert_eq!(back.bytes(), 800);
        assert!(store.get(&big).is_none());
        assert_eq!(store.len(), 2);
    }
}
