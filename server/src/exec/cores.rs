//! The pool's cores, shared by its workers when each case's thread count follows its size
//! ([`crate::exec::pool::Split::BySize`]): a worker holds one core while it looks for work,
//! and a case that should run on more waits for them with its lease renewed.
//!
//! A case that wants more cores first gives back the one it holds, then waits until enough
//! are free. While any case waits, no worker takes a core to start another: so two workers
//! that each hold one core never wait for each other's (no deadlock), and a stream of
//! small cases cannot keep a large one waiting for ever (it gets the cores as soon as the
//! cases that run have ended).
//!
//! One worker at a time claims a case ([`CoreBudget::turn`]), and keeps the turn until its
//! case holds the cores it runs on: so a second case is not claimed while the first waits
//! for the cores. At most one claimed case waits (shown as running at progress 0, its
//! lease renewed), and only while a smaller case holds the other core. The turn is taken
//! before any core (a worker never holds a core while it waits for the turn), and every
//! wait under the turn ends on shutdown.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// How often a waiting worker looks at its stop condition.
const RECHECK: Duration = Duration::from_millis(50);

/// The cores of a pool.
#[derive(Debug)]
pub struct CoreBudget {
    total: usize,
    state: Mutex<State>,
    changed: Condvar,
    turn: Mutex<()>,
}

#[derive(Debug)]
struct State {
    free: usize,
    /// Cases waiting for more cores than they held.
    waiting: usize,
}

/// Cores held, given back when dropped.
#[derive(Debug)]
pub struct Cores {
    budget: Arc<CoreBudget>,
    held: usize,
}

impl CoreBudget {
    pub fn new(total: usize) -> Arc<CoreBudget> {
        let total = total.max(1);
        Arc::new(CoreBudget {
            total,
            state: Mutex::new(State {
                free: total,
                waiting: 0,
            }),
            changed: Condvar::new(),
            turn: Mutex::new(()),
        })
    }

    /// The turn to claim a case: held from before its first core until it holds them all.
    pub fn turn(&self) -> MutexGuard<'_, ()> {
        self.turn.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn total(&self) -> usize {
        self.total
    }

    /// One core, once one is free and no case waits for more; `None` if `stop()` turns
    /// true first.
    pub fn take_one(self: &Arc<Self>, stop: impl Fn() -> bool) -> Option<Cores> {
        let mut s = self.lock();
        loop {
            if stop() {
                return None;
            }
            if s.free >= 1 && s.waiting == 0 {
                s.free -= 1;
                return Some(Cores {
                    budget: self.clone(),
                    held: 1,
                });
            }
            s = self.wait(s);
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn wait<'a>(&self, s: MutexGuard<'a, State>) -> MutexGuard<'a, State> {
        match self.changed.wait_timeout(s, RECHECK) {
            Ok((s, _)) => s,
            Err(e) => e.into_inner().0,
        }
    }
}

impl Cores {
    pub fn count(&self) -> usize {
        self.held
    }

    /// Holds up to `want` cores if that many are free now and no case waits for cores;
    /// `true` if it holds `want` (at most the pool's). Never waits.
    pub fn try_widen(&mut self, want: usize) -> bool {
        let budget = self.budget.clone();
        let want = want.clamp(1, budget.total);
        if self.held >= want {
            return true;
        }
        let mut s = budget.lock();
        let more = want - self.held;
        if s.waiting > 0 || s.free < more {
            return false;
        }
        s.free -= more;
        self.held = want;
        true
    }

    /// Holds `want` cores (at most the pool's), waiting for them as described in the module
    /// documentation. `false` if `stop()` turned true first; the cores held are then none,
    /// and the case must not run.
    pub fn widen(&mut self, want: usize, stop: impl Fn() -> bool) -> bool {
        let budget = self.budget.clone();
        let want = want.clamp(1, budget.total);
        if self.held >= want {
            return true;
        }
        let mut s = budget.lock();
        s.free += std::mem::take(&mut self.held);
        s.waiting += 1;
        budget.changed.notify_all();
        loop {
            if stop() {
                s.waiting -= 1;
                budget.changed.notify_all();
                return false;
            }
            if s.free >= want {
                s.free -= want;
                s.waiting -= 1;
                self.held = want;
                return true;
            }
            s = budget.wait(s);
        }
    }
}

impl Drop for Cores {
    fn drop(&mut self) {
        if self.held > 0 {
            let mut s = self.budget.lock();
            s.free += self.held;
            self.budget.changed.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::Instant;

    fn never() -> bool {
        false
    }

    /// A worker asking for a core gets none within a fifth of a second.
    fn none_free_for_a_while(budget: &Arc<CoreBudget>) -> bool {
        let t0 = Instant::now();
        budget
            .take_one(|| t0.elapsed() > Duration::from_millis(200))
            .is_none()
    }

    #[test]
    fn one_core_each_until_none_is_free() {
        let budget = CoreBudget::new(2);
        let a = budget.take_one(never).unwrap();
        let _b = budget.take_one(never).unwrap();
        // None free: a third worker waits (until its stop condition ends the wait).
        assert!(none_free_for_a_while(&budget));
        drop(a);
        assert_eq!(budget.take_one(never).unwrap().count(), 1);
    }

    #[test]
    fn a_case_widens_once_the_other_ends_and_blocks_new_cases_meanwhile() {
        let budget = CoreBudget::new(2);
        let small = budget.take_one(never).unwrap();
        let mut big = budget.take_one(never).unwrap();
        let widened = Arc::new(AtomicBool::new(false));
        let waiter = {
            let widened = widened.clone();
            std::thread::spawn(move || {
                assert!(big.widen(2, never));
                widened.store(true, Ordering::SeqCst);
                big
            })
        };
        // The wide case gave its core back while it waits, yet no new case may take it.
        std::thread::sleep(Duration::from_millis(200));
        assert!(!widened.load(Ordering::SeqCst));
        assert!(none_free_for_a_while(&budget));
        drop(small);
        let big = waiter.join().unwrap();
        assert_eq!(big.count(), 2);
        // Both cores are taken until the wide case ends.
        assert!(budget.take_one(|| true).is_none());
        drop(big);
        assert!(budget.take_one(never).is_some());
    }

    #[test]
    fn two_cases_that_both_widen_run_one_after_the_other() {
        // Each holds one core and wants two: the one that does not get them first does not
        // keep its core (or neither would run).
        let budget = CoreBudget::new(2);
        let threads: Vec<_> = (0..2)
            .map(|_| {
                let mut c = budget.take_one(never).unwrap();
                std::thread::spawn(move || {
                    assert!(c.widen(2, never));
                    assert_eq!(c.count(), 2);
                    std::thread::sleep(Duration::from_millis(50));
                })
            })
            .collect();
        for t in threads {
            t.join().unwrap();
        }
        assert_eq!(budget.lock().free, 2);
        assert_eq!(budget.lock().waiting, 0);
    }

    #[test]
    fn a_stopped_wait_holds_nothing_and_lets_others_start() {
        let budget = CoreBudget::new(2);
        let other = budget.take_one(never).unwrap();
        let mut c = budget.take_one(never).unwrap();
        let t0 = Instant::now();
        assert!(!c.widen(2, || t0.elapsed() > Duration::from_millis(100)));
        assert_eq!(c.count(), 0);
        drop(c);
        assert_eq!(budget.take_one(never).unwrap().count(), 1);
        drop(other);
    }

    #[test]
    fn trying_to_widen_takes_only_free_cores_and_never_waits() {
        let budget = CoreBudget::new(2);
        let mut a = budget.take_one(never).unwrap();
        let b = budget.take_one(never).unwrap();
        assert!(!a.try_widen(2));
        assert_eq!(a.count(), 1);
        drop(b);
        assert!(a.try_widen(2));
        assert_eq!(a.count(), 2);
        drop(a);
        assert_eq!(budget.lock().free, 2);
    }

    #[test]
    fn more_than_the_pool_has_is_all_of_it() {
        let budget = CoreBudget::new(2);
        let mut c = budget.take_one(never).unwrap();
        assert!(c.widen(8, never));
        assert_eq!(c.count(), 2);
    }
}
