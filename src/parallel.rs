//! Splitting work over rayon's threads with waits that poll instead of
//! sleeping.
//!
//! rayon's `join` and parallel iterators wait on a latch: after about 32
//! empty polls the waiting thread goes to sleep, and the thread that
//! finishes the other half wakes it. The fused layers split each product in
//! two, and the half that finishes first often waits longer than those polls
//! (measured with `perf sched`: five sleeps per vehicle iteration on the
//! loop's own thread, and 42 µs median from the wake-up to running again on
//! this virtual machine). The waits here poll for rayon work and yield the
//! core between polls, as the spinners of [`crate::trainer::in_pool`] do, so
//! a waiting thread is running when its partner's half is done.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, PoisonError};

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
