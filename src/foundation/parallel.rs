//! Splitting work over rayon's threads with waits that poll instead of
//! sleeping.
//!
//! rayon's `join` and parallel iterators wait on a latch: after about 32
//! empty polls the waiting thread goes to sleep, and the thread that
//! finishes the other half wakes it. The fused layers split each product in
//! two, and the half that finishes first often waits longer than those
//! polls, and a wake-up costs more than the wait (docs/performance.md,
//! "Measurements behind the code's choices"). The waits here poll for rayon
//! work and yield the
//! core between polls, as the spinners of [`in_pool`] do, so
//! a waiting thread is running when its partner's half is done.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};

use crate::foundation::compute::BackendKind;

/// `f(i, task)` for every task, on as many of the pool's threads as there
/// are tasks; the results in task order. Which thread runs a task does not
/// change its result.
pub fn map_tasks<I: Send, R: Send>(tasks: Vec<I>, f: impl Fn(usize, I) -> R + Sync) -> Vec<R> {
    let n = tasks.len();
    let helpers = n.min(rayon::current_num_threads()).saturating_sub(1);
    if helpers == 0 {
        return tasks
            .into_iter()
            .enumerate()
            .map(|(i, t)| f(i, t))
            .collect();
    }
    let inputs: Vec<Mutex<Option<I>>> = tasks.into_iter().map(|t| Mutex::new(Some(t))).collect();
    let outputs: Vec<Mutex<Option<R>>> = (0..n).map(|_| Mutex::new(None)).collect();
    let (next, finished) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let work = || {
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                return;
            }
            // Counted on the way out, a panic included, so the wait below
            // ends and the scope passes the panic on.
            let _finished = AddOnDrop(&finished);
            let task = inputs[i]
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .take()
                .expect("each task is claimed once");
            let output = f(i, task);
            *outputs[i].lock().unwrap_or_else(PoisonError::into_inner) = Some(output);
        }
    };
    rayon::scope(|scope| {
        for _ in 0..helpers {
            scope.spawn(|_| work());
        }
        work();
        while finished.load(Ordering::Acquire) < n {
            if rayon::yield_now() != Some(rayon::Yield::Executed) {
                std::thread::yield_now();
            }
        }
    });
    outputs
        .into_iter()
        .map(|o| {
            o.into_inner()
                .unwrap_or_else(PoisonError::into_inner)
                .expect("every task ran")
        })
        .collect()
}

/// `(a(), b())`, side by side on the pool's threads.
pub fn join<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    let sides = map_tasks(vec![Side::A(a), Side::B(b)], |_, side| match side {
        Side::A(a) => Side::A(a()),
        Side::B(b) => Side::B(b()),
    });
    match <[_; 2]>::try_from(sides) {
        Ok([Side::A(a), Side::B(b)]) => (a, b),
        _ => unreachable!("map_tasks keeps the tasks' order"),
    }
}

/// One of [`join`]'s two sides: its closure, then its result.
enum Side<A, B> {
    A(A),
    B(B),
}

/// Adds one to its counter when dropped.
struct AddOnDrop<'a>(&'a AtomicUsize);

impl Drop for AddOnDrop<'_> {
    fn drop(&mut self) {
        self.0.fetch_add(1, Ordering::Release);
    }
}

/// Run `f` (a loop of iterations, an audit, on `backend`) on a thread pool of its own,
/// as many threads as rayon's global pool, whose other threads, on burn-flex,
/// spin looking for work until `f` returns.
///
/// The fused layers split each product over the pool's threads, thirty-odd
/// times an iteration, between stretches of small serial work. Issued from a
/// worker, a split hands off to a sibling instead of parking the caller. A
/// sibling left idle in rayon's own loop goes to sleep within microseconds,
/// and waking it costs more than a small layer's work; spinning, it takes
/// the split at once. Between polls a spinner yields its core to any other
/// runnable thread, so runs in parallel processes share the cores. The
/// pool is the run's own, so runs in parallel threads (tests) never run
/// each other's spinners. burn-ndarray gets no spinners: its products run
/// on `matrixmultiply`'s own threads, which a spinner would starve. Each
/// of these was measured (docs/performance.md, "Measurements behind the
/// code's choices").
pub fn in_pool<R: Send>(backend: BackendKind, f: impl FnOnce() -> R + Send) -> R {
    let threads = rayon::current_num_threads();
    let spinners = match backend {
        BackendKind::Flex => threads - 1,
        BackendKind::Ndarray => 0,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool like rayon's global one");
    let (started, done) = (AtomicUsize::new(0), AtomicBool::new(false));
    pool.scope(|scope| {
        for _ in 0..spinners {
            scope.spawn(|_| {
                started.fetch_add(1, Ordering::AcqRel);
                while !done.load(Ordering::Acquire) {
                    if rayon::yield_now() != Some(rayon::Yield::Executed) {
                        std::thread::yield_now();
                    }
                }
            });
        }
        // Every spinner on its own thread before `f` starts: a spinner left
        // in this thread's queue could be run by `f`'s own waits, forever.
        while started.load(Ordering::Acquire) < spinners {
            std::hint::spin_loop();
        }
        // Set on the way out, a panic included (else the scope would wait
        // for the spinners forever).
        let _done = SetOnDrop(&done);
        f()
    })
}

/// Sets its flag when dropped.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_come_in_task_order() {
        let squares = map_tasks((0..37u64).collect(), |i, t| {
            assert_eq!(i as u64, t);
            t * t
        });
        assert_eq!(squares, (0..37u64).map(|t| t * t).collect::<Vec<_>>());
    }

    #[test]
    fn join_returns_both_sides() {
        assert_eq!(join(|| 1, || "two"), (1, "two"));
    }

    #[test]
    fn a_panicking_task_panics_the_caller() {
        let outcome = std::panic::catch_unwind(|| {
            map_tasks(vec![1, 2, 3, 4], |_, t| {
                assert_ne!(t, 3, "task 3 fails");
                t
            })
        });
        assert!(outcome.is_err());
    }
}
