//! The service's async runtime: one worker thread per CPU, each kept on its own CPU.
//!
//! Session steps run on the async workers themselves (`sessions::run_step`), so a worker
//! that waits for a CPU delays every step queued on it. Measured with `perf sched` under
//! `examples/loadgen.rs` (100 WebSocket sessions at 50 Hz on two CPUs), that wait came from
//! the two workers stacking on one CPU: a worker waking its idle sibling to share its
//! queue has the kernel place the sibling on its own CPU (the other one was busy with the
//! client) and be preempted by it — then wait up to 10 ms behind it while the other CPU ran
//! only the `SCHED_IDLE` planner thread, which keeps the kernel from pulling the waiting
//! worker over (a CPU running an idle-class thread never goes idle, and the periodic load
//! balance runs every few ticks). Kept one per CPU, the workers never queue behind each
//! other; the planner thread still takes whatever CPU time they leave.
//!
//! Heavy work — plans, session creations, state documents, CSV, steps with many obstacles —
//! runs on the blocking pool through [`spawn_heavy`], whose threads run below the async
//! workers' priority ([`HEAVY_NICE`]): measured with `scripts/attacks.sh`, a worker that has a
//! step to run while a blocking thread serialises a state document on its CPU otherwise waits
//! for the rest of that thread's time slice (round-trip p99 of four 50 Hz sessions 0.4 →
//! 5–7 ms). A waking worker now preempts such a thread at once, and heavy work still gets every
//! CPU cycle the steps leave.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The niceness of the blocking pool's threads while they run [`spawn_heavy`] work: nine
/// steps below the async workers (about a tenth of their CPU share when both want a CPU).
pub const HEAVY_NICE: i32 = 9;

/// Most blocking-pool threads: plans, creations and large bodies are bounded by their own
/// slots; state documents, CSV and large steps queue for a thread beyond this (tokio's
/// default, 512, let 32 clients creating sessions raise the server's threads 5 → 51).
pub const MAX_BLOCKING_THREADS: usize = 32;

/// Runs `f` on the blocking pool, below the async workers' priority (module docs). Where the
/// priority cannot be lowered, `f` runs at the workers' own (logged once per thread).
pub fn spawn_heavy<F, R>(f: F) -> tokio::task::JoinHandle<R>
where
    F: FnOnce() -> R + Send + 'static,
    R: Send + 'static,
{
    tokio::task::spawn_blocking(move || {
        lower_once();
        crate::preempt::mark_heavy();
        f()
    })
}

/// Lowers the calling thread to [`HEAVY_NICE`], once per thread.
fn lower_once() {
    thread_local! {
        static LOWERED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    }
    if LOWERED.get() {
        return;
    }
    LOWERED.set(true);
    use thread_priority::{ThreadPriority, ThreadPriorityValue, set_current_thread_priority};
    // thread-priority maps 0 … 99 onto niceness 19 … −20: 23 is niceness 9.
    let lowered = ThreadPriorityValue::try_from(23u8)
        .map_err(|e| format!("{e:?}"))
        .and_then(|p| {
            set_current_thread_priority(ThreadPriority::Crossplatform(p))
                .map_err(|e| format!("{e:?}"))
        });
    if let Err(e) = lowered {
        tracing::debug!("a blocking thread keeps the workers' priority: {e}");
    }
}

/// Whether the workers are kept one per CPU ([`build`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pinning {
    /// When this process may run on exactly as many CPUs as it has workers (one each), and
    /// on at least two: not when it shares a larger machine under a CPU quota, where
    /// keeping to two chosen CPUs could put it behind another process's work.
    Auto,
    /// Never.
    Off,
}

/// How [`build`] placed the workers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Placement {
    /// The async worker threads.
    pub workers: usize,
    /// The CPUs they are kept on, one each in order; empty when they are not kept.
    pub cpus: Vec<usize>,
    /// Why they are not kept on CPUs, when they are not.
    pub unpinned: Option<String>,
}

/// A multi-thread runtime with I/O and timers, one worker per CPU this process may use.
/// With `pinning`, each worker moves itself to its own CPU before it first waits for work
/// (tokio's park hook, which runs on worker threads only — the blocking pool's threads,
/// and the planner thread, stay free to run anywhere).
pub fn build(pinning: Pinning) -> std::io::Result<(tokio::runtime::Runtime, Placement)> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    let allowed = core_affinity::get_core_ids().unwrap_or_default();
    let unpinned = match pinning {
        Pinning::Off => Some("turned off".to_owned()),
        Pinning::Auto if workers < 2 => Some("one CPU".to_owned()),
        Pinning::Auto if allowed.len() != workers => Some(format!(
            "{workers} workers may run on {} CPUs (a CPU quota): left to the kernel",
            allowed.len()
        )),
        Pinning::Auto => None,
    };
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    builder
        .worker_threads(workers)
        .max_blocking_threads(MAX_BLOCKING_THREADS)
        .enable_all();
    let cpus: Vec<usize> = if unpinned.is_none() {
        let next = Arc::new(AtomicUsize::new(0));
        let cores = allowed.clone();
        builder.on_thread_park(move || {
            thread_local! {
                static PLACED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
            }
            if !PLACED.get() {
                PLACED.set(true);
                let k = next.fetch_add(1, Ordering::Relaxed);
                if let Some(&core) = cores.get(k % cores.len().max(1))
                    && !core_affinity::set_for_current(core)
                {
                    tracing::warn!(
                        cpu = core.id,
                        "an async worker could not be kept on its CPU"
                    );
                }
            }
        });
        allowed.iter().map(|c| c.id).collect()
    } else {
        Vec::new()
    };
    let runtime = builder.build()?;
    Ok((
        runtime,
        Placement {
            workers,
            cpus,
            unpinned,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Heavy work runs below the async workers: its thread's niceness is [`HEAVY_NICE`]
    /// (where the OS lets a thread lower itself, as Linux always does).
    #[cfg(target_os = "linux")]
    #[test]
    fn heavy_work_runs_below_the_workers() {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .build()
            .expect("runtime");
        // The calling thread's niceness: field 19 of its stat line, the 17th after the name.
        let nice = || -> i32 {
            let stat = std::fs::read_to_string("/proc/thread-self/stat").expect("stat");
            let after_name = stat.rsplit_once(')').expect("a name").1;
            after_name
                .split_whitespace()
                .nth(16)
                .and_then(|n| n.parse().ok())
                .expect("niceness")
        };
        let (worker, heavy) = runtime.block_on(async {
            let worker = nice();
            let heavy = spawn_heavy(nice).await.expect("heavy work");
            (worker, heavy)
        });
        assert_eq!(heavy, worker + HEAVY_NICE, "heavy {heavy}, worker {worker}");
    }

    /// Each worker, once it has waited for work, runs on one CPU of its own; unpinned, a
    /// worker may run on every CPU the process may.
    #[test]
    fn pinned_workers_keep_one_cpu_each() {
        let all = core_affinity::get_core_ids().unwrap_or_default().len();
        for pinning in [Pinning::Auto, Pinning::Off] {
            let (runtime, placement) = build(pinning).expect("a runtime");
            let pinned = placement.unpinned.is_none();
            assert_eq!(pinned, !placement.cpus.is_empty());
            if pinning == Pinning::Off {
                assert!(!pinned);
            }
            // Let every worker park once (each pins itself then), then ask each of many
            // tasks where it runs.
            std::thread::sleep(std::time::Duration::from_millis(50));
            let seen: Vec<(std::thread::ThreadId, usize, Vec<usize>)> = runtime.block_on(async {
                let mut handles = Vec::new();
                for _ in 0..64 {
                    handles.push(tokio::spawn(async {
                        tokio::task::yield_now().await;
                        let ids = core_affinity::get_core_ids().unwrap_or_default();
                        (
                            std::thread::current().id(),
                            ids.len(),
                            ids.iter().map(|c| c.id).collect::<Vec<_>>(),
                        )
                    }));
                }
                let mut out = Vec::new();
                for h in handles {
                    out.push(h.await.expect("a task"));
                }
                out
            });
            let mut by_thread = std::collections::HashMap::new();
            for (thread, n, ids) in seen {
                if pinned {
                    assert_eq!(n, 1, "a pinned worker may run on {ids:?}");
                    let first = by_thread.entry(thread).or_insert_with(|| ids.clone());
                    assert_eq!(*first, ids, "a worker moved between CPUs");
                    assert!(placement.cpus.contains(&ids[0]));
                } else {
                    assert_eq!(n, all, "an unpinned worker is kept to {ids:?}");
                }
            }
            if pinned {
                let mut cpus: Vec<_> = by_thread.values().map(|ids| ids[0]).collect();
                let before = cpus.len();
                cpus.sort_unstable();
                cpus.dedup();
                assert_eq!(cpus.len(), before, "two workers share a CPU");
            }
        }
    }
}
