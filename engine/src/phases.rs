//! One parallel region per time step (or per block of steps), in phases.
//!
//! A step has two parallel stages, the contact forces and the integration, and the second
//! needs all of the first. As two rayon fork-joins, every step woke the sleeping worker
//! twice (a futex and, in a VM, an interprocessor interrupt): on the 2-core machine 18 % of
//! the two cores sat idle and 9 % went to the kernel (docs/PERFORMANCE.md). Here the threads
//! of one region claim fixed-size chunks of a phase (the owner from the front, the other
//! task from the back), and a thread that runs out of chunks spins until every chunk of the
//! phase is done before it starts on the next phase.
//!
//! No deadlock, whatever the pool is doing: a thread waits only for chunks that another
//! thread has already claimed and is working on, so a task that starts late (or never, if
//! the pool is busy elsewhere) finds the phase done and moves on; the region's owner alone
//! can do all the work. This holds as long as the phase closures do not themselves block on
//! rayon (`join`, parallel iterators): a thread blocked there may steal its own region's
//! other task and then wait for the chunk it is itself working on. A panic in a phase stops
//! the waiting (see [`Poison`]) and reaches the caller.
//!
//! Determinism: a chunk's result depends only on the chunk, never on the thread that
//! computed it; what the chunks share is reduced with order-free operations (integer sums,
//! max, min).
//!
//! The phases read whole what the other phase writes in parts, which Rust's borrows cannot
//! express across the spin. [`two_phases`] and [`phase_pairs`] (a sequence of such pairs,
//! for the time-skewed blocks of `step`) are the safe interface: they alone hand out the
//! views, each in the phase where it is exclusive. This module and the lane types `step::avx2`
//! and `step::avx512` (intrinsics, vector loads and stores) are the only places in the
//! project that use `unsafe`.
#![allow(unsafe_code)]

use std::marker::PhantomData;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

/// Spins of [`Phase::wait`] before it yields. A spin (x86 PAUSE) is about 40-140 cycles
/// depending on the core, so this is roughly 0.3-0.9 ms at 2.6 GHz (an estimate, not
/// measured): far longer than the usual wait at the end of a phase (about one chunk, a few
/// microseconds), and short against a scheduler time slice.
const SPINS_BEFORE_YIELD: u32 = 1 << 14;

/// The chunks of one phase: claimed one at a time, counted when done. The region's owner
/// claims from the front, the other tasks from the back, so that from one step to the next
/// each thread works on much the same chunks in both phases: particles and contacts are
/// both in memory (column) order, so the chunks a thread integrates are mostly those whose
/// forces it computed, and their data stays in that core's cache.
#[derive(Debug)]
struct Phase {
    /// Unclaimed chunks are `front..back`: `front` in the low 32 bits, `back` in the high.
    span: AtomicU64,
    done: AtomicUsize,
    chunk: usize,
    /// The items are `start..start + len`.
    start: usize,
    len: usize,
    chunks: usize,
}

impl Phase {
    /// A phase over `len` items in chunks of `chunk`.
    #[cfg(test)]
    fn new(len: usize, chunk: usize) -> Self {
        Phase::over(0..len, chunk)
    }

    /// A phase over the items `items` in chunks of `chunk` (from its start).
    fn over(items: Range<usize>, chunk: usize) -> Self {
        let len = items.end.saturating_sub(items.start);
        let chunks = len.div_ceil(chunk);
        assert!(chunks < 1 << 32, "fewer than 2^32 chunks");
        Phase {
            span: AtomicU64::new((chunks as u64) << 32),
            done: AtomicUsize::new(0),
            chunk,
            start: items.start,
            len,
            chunks,
        }
    }

    /// The items of the first (`from_front`) or last unclaimed chunk, or `None` when all
    /// are claimed.
    fn claim(&self, from_front: bool) -> Option<Range<usize>> {
        let mut span = self.span.load(Ordering::Relaxed);
        loop {
            let (front, back) = (span & 0xffff_ffff, span >> 32);
            if front >= back {
                return None;
            }
            let (c, next) = if from_front {
                (front, span + 1)
            } else {
                (back - 1, span - (1 << 32))
            };
            match self
                .span
                .compare_exchange_weak(span, next, Ordering::Relaxed, Ordering::Relaxed)
            {
                Ok(_) => {
                    // c * chunk < len here, so neither sum overflows.
                    let start = c as usize * self.chunk;
                    let end = start + self.chunk.min(self.len - start);
                    return Some(self.start + start..self.start + end);
                }
                Err(now) => span = now,
            }
        }
    }

    /// Marks one claimed chunk done; its writes happen before [`Phase::wait`] returns.
    fn finish(&self) {
        self.done.fetch_add(1, Ordering::Release);
    }

    /// Waits until every chunk is done. Each chunk not yet done is claimed by a thread that is
    /// working on it, so this ends. It spins first (the usual wait is a few microseconds,
    /// far shorter than a sleep and a wake-up), then yields the core, in case the thread it
    /// waits for shares the core with other work. It returns early when `poisoned` is set:
    /// a chunk's thread panicked and will never finish it.
    fn wait(&self, poisoned: &AtomicBool) {
        let mut spins = 0u32;
        while self.done.load(Ordering::Acquire) < self.chunks {
            if poisoned.load(Ordering::Relaxed) {
                return;
            }
            if spins < SPINS_BEFORE_YIELD {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// Sets its flag if dropped while its thread unwinds from a panic, so that the threads
/// waiting for that thread's chunk stop waiting (the panic then reaches the caller through
/// `rayon::scope`).
struct Poison<'a>(&'a AtomicBool);

impl Drop for Poison<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

/// A slice lent to [`two_phases`]: the region's tasks read it whole in one phase and write it
/// in disjoint chunks in the other. It keeps the slice mutably borrowed for `'a`.
#[derive(Debug)]
struct Shared<'a, T> {
    ptr: *mut T,
    len: usize,
    _borrow: PhantomData<&'a mut [T]>,
}

// SAFETY: a `Shared` is only a pointer; every access goes through the unsafe methods below,
// whose callers guarantee that no element is written while it is read or written elsewhere.
unsafe impl<T: Send> Send for Shared<'_, T> {}
unsafe impl<T: Send + Sync> Sync for Shared<'_, T> {}

impl<'a, T> Shared<'a, T> {
    fn new(s: &'a mut [T]) -> Self {
        Shared {
            ptr: s.as_mut_ptr(),
            len: s.len(),
            _borrow: PhantomData,
        }
    }

    /// The whole slice, to read.
    ///
    /// # Safety
    /// No element may be written, through [`Shared::part`] or otherwise, while the returned
    /// borrow lives.
    unsafe fn whole(&self) -> &[T] {
        // SAFETY: the pointer and length come from a slice borrowed for 'a; nothing writes.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }

    /// The elements of `r`, to write.
    ///
    /// # Safety
    /// No other borrow of these elements (from [`Shared::whole`] or another `part`) may live
    /// while the returned one does.
    #[allow(clippy::mut_from_ref)]
    unsafe fn part(&self, r: Range<usize>) -> &mut [T] {
        assert!(
            r.start <= r.end && r.end <= self.len,
            "a chunk within the slice"
        );
        // SAFETY: in bounds (checked), exclusive (caller).
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.end - r.start) }
    }
}

/// Runs two phases as one parallel region on the current rayon pool.
///
/// `a` is five slices of one length, `b` two. Phase 1 goes over the items `0..len_b` of `b`
/// in chunks of `chunk_b`: `first(a, r, b_r)` reads all of `a` and writes chunk `r` of `b`.
/// Once every chunk of phase 1 is done, phase 2 goes over `0..len_a` of `a` in chunks of
/// `chunk_a`: `second(b, r, a_r)` reads all of `b` and writes chunk `r` of `a`. `len_a` and
/// `len_b` may be shorter than the slices (the rest is read, never written). The views live
/// only for one call of `first` or `second`, which must not block on rayon (module
/// documentation). Returns when the calling thread saw phase 1 done (`None` if a panic cut
/// it short), for the step's timings.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn two_phases<A1, A2, A3, A4, A5, B1, B2, F1, F2>(
    a: (&mut [A1], &mut [A2], &mut [A3], &mut [A4], &mut [A5]),
    len_a: usize,
    chunk_a: usize,
    b: (&mut [B1], &mut [B2]),
    len_b: usize,
    chunk_b: usize,
    first: F1,
    second: F2,
) -> Option<Instant>
where
    A1: Send + Sync,
    A2: Send + Sync,
    A3: Send + Sync,
    A4: Send + Sync,
    A5: Send + Sync,
    B1: Send + Sync,
    B2: Send + Sync,
    F1: for<'s> Fn(
            (&'s [A1], &'s [A2], &'s [A3], &'s [A4], &'s [A5]),
            Range<usize>,
            (&'s mut [B1], &'s mut [B2]),
        ) + Sync,
    F2: for<'s> Fn(
            (&'s [B1], &'s [B2]),
            Range<usize>,
            (
                &'s mut [A1],
                &'s mut [A2],
                &'s mut [A3],
                &'s mut [A4],
                &'s mut [A5],
            ),
        ) + Sync,
{
    phase_pairs(
        a,
        chunk_a,
        b,
        chunk_b,
        &[(0..len_b, 0..len_a)],
        |a, r, b, _| first(a, r, b),
        |b, r, a, _| second(b, r, a),
    )
}

/// Runs pairs of phases, one pair after the other, as one parallel region on the current
/// rayon pool: for each stage `k`, `(items_b, items_a) = stages[k]`, phase 1 goes over the
/// items `items_b` of `b` in chunks of `chunk_b` (`first(a, r, b_r, k)` reads all of `a`
/// and writes chunk `r` of `b`); once all of it is done, phase 2 goes over `items_a` of `a`
/// in chunks of `chunk_a` (`second(b, r, a_r, k)` reads all of `b` and writes chunk `r` of
/// `a`); and once all of that is done, the next stage starts. So every stage sees all of
/// the stages before it, in order, as on one thread. As [`two_phases`] otherwise.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn phase_pairs<A1, A2, A3, A4, A5, B1, B2, F1, F2>(
    a: (&mut [A1], &mut [A2], &mut [A3], &mut [A4], &mut [A5]),
    chunk_a: usize,
    b: (&mut [B1], &mut [B2]),
    chunk_b: usize,
    stages: &[(Range<usize>, Range<usize>)],
    first: F1,
    second: F2,
) -> Option<Instant>
where
    A1: Send + Sync,
    A2: Send + Sync,
    A3: Send + Sync,
    A4: Send + Sync,
    A5: Send + Sync,
    B1: Send + Sync,
    B2: Send + Sync,
    F1: for<'s> Fn(
            (&'s [A1], &'s [A2], &'s [A3], &'s [A4], &'s [A5]),
            Range<usize>,
            (&'s mut [B1], &'s mut [B2]),
            usize,
        ) + Sync,
    F2: for<'s> Fn(
            (&'s [B1], &'s [B2]),
            Range<usize>,
            (
                &'s mut [A1],
                &'s mut [A2],
                &'s mut [A3],
                &'s mut [A4],
                &'s mut [A5],
            ),
            usize,
        ) + Sync,
{
    let (n_a, n_b) = (a.0.len(), b.0.len());
    assert!(
        a.1.len() == n_a
            && a.2.len() == n_a
            && a.3.len() == n_a
            && a.4.len() == n_a
            && b.1.len() == n_b,
        "slices of one length"
    );
    assert!(
        stages.iter().all(|(rb, ra)| rb.start <= rb.end
            && rb.end <= n_b
            && ra.start <= ra.end
            && ra.end <= n_a),
        "phases within the slices"
    );
    let pair = |(rb, ra): &(Range<usize>, Range<usize>)| {
        (
            Phase::over(rb.clone(), chunk_b),
            Phase::over(ra.clone(), chunk_a),
        )
    };
    // One stage (a plain step, `two_phases`) on the stack, so that it allocates nothing.
    let (one, many);
    let phases: &[(Phase, Phase)] = if let [stage] = stages {
        one = [pair(stage)];
        &one
    } else {
        many = stages.iter().map(pair).collect::<Vec<_>>();
        &many
    };
    let a = (
        Shared::new(a.0),
        Shared::new(a.1),
        Shared::new(a.2),
        Shared::new(a.3),
        Shared::new(a.4),
    );
    let b = (Shared::new(b.0), Shared::new(b.1));
    let poisoned = AtomicBool::new(false);
    let work = |owner: bool| -> Option<Instant> {
        let _poison = Poison(&poisoned);
        let mut first_done = None;
        for (k, (phase_b, phase_a)) in phases.iter().enumerate() {
            while let Some(r) = phase_b.claim(owner) {
                // SAFETY: `a` is written only in phase 2 of a stage, which no thread starts
                // before every chunk of the stage's phase 1 is done (the wait below), and
                // phase 1 of the next stage starts only once all of that phase 2 is done;
                // chunk r of `b` is this thread's alone (claimed once). The views do not
                // outlive this call of `first` (its signature), and the slices are borrowed
                // for the whole of `phase_pairs`.
                unsafe {
                    first(
                        (
                            a.0.whole(),
                            a.1.whole(),
                            a.2.whole(),
                            a.3.whole(),
                            a.4.whole(),
                        ),
                        r.clone(),
                        (b.0.part(r.clone()), b.1.part(r)),
                        k,
                    );
                }
                phase_b.finish();
            }
            phase_b.wait(&poisoned);
            if poisoned.load(Ordering::Relaxed) {
                return None;
            }
            first_done.get_or_insert_with(Instant::now);
            while let Some(r) = phase_a.claim(owner) {
                // SAFETY: this stage's phase 1 is over, so `b` is only read and nothing
                // reads `a`; chunk r of `a` is this thread's alone.
                unsafe {
                    second(
                        (b.0.whole(), b.1.whole()),
                        r.clone(),
                        (
                            a.0.part(r.clone()),
                            a.1.part(r.clone()),
                            a.2.part(r.clone()),
                            a.3.part(r.clone()),
                            a.4.part(r),
                        ),
                        k,
                    );
                }
                phase_a.finish();
            }
            phase_a.wait(&poisoned);
            if poisoned.load(Ordering::Relaxed) {
                return None;
            }
        }
        first_done
    };
    // One task per thread at most, and none beyond the chunks there are.
    let most_chunks = phases
        .iter()
        .map(|(pb, pa)| pa.chunks.max(pb.chunks))
        .max()
        .unwrap_or(0);
    let tasks = rayon::current_num_threads().min(most_chunks).max(1);
    rayon::scope(|s| {
        for _ in 1..tasks {
            s.spawn(|_| {
                work(false);
            });
        }
        work(true)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_the_items_once() {
        let p = Phase::new(10, 4);
        assert_eq!(p.chunks, 3);
        assert_eq!(p.claim(true), Some(0..4));
        assert_eq!(p.claim(false), Some(8..10));
        assert_eq!(p.claim(false), Some(4..8));
        assert_eq!(p.claim(true), None);
        assert_eq!(p.claim(false), None);
        assert_eq!(Phase::new(0, 4).claim(true), None);
    }

    #[test]
    fn a_panic_in_the_first_phase_reaches_the_caller_instead_of_hanging() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (mut a, mut a2, mut a3, mut a4, mut a5) = (
            vec![0u8; 64],
            vec![0u8; 64],
            vec![0u8; 64],
            vec![0u8; 64],
            vec![0u8; 64],
        );
        let (mut b, mut b2) = (vec![0u8; 64], vec![0u8; 64]);
        let r = pool.install(|| {
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                two_phases(
                    (&mut a, &mut a2, &mut a3, &mut a4, &mut a5),
                    64,
                    8,
                    (&mut b, &mut b2),
                    64,
                    8,
                    |_, r, _| assert!(r.start != 24, "chunk 3 fails"),
                    |_, _, _| {},
                )
            }))
        });
        assert!(r.is_err());
    }

    #[test]
    fn stages_run_in_order_as_on_one_thread() {
        // Each stage reads neighbours that the stage before wrote, over ranges that shift
        // from stage to stage; any thread count must give the serial result.
        let n = 3_000;
        let stages: Vec<(Range<usize>, Range<usize>)> = (0..7)
            .map(|k| (k * 100..n - k * 50, k * 70..n - k * 30))
            .collect();
        let mut want: Vec<u64> = (0..n as u64).collect();
        let mut want_b = vec![0u64; n];
        for (k, (rb, ra)) in stages.iter().enumerate() {
            for i in rb.clone() {
                want_b[i] = want[i] + want[(i + 1) % n] + k as u64;
            }
            for i in ra.clone() {
                want[i] = want_b[i] ^ want_b[(i + n - 1) % n];
            }
        }
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut a: Vec<u64> = (0..n as u64).collect();
            let (mut a2, mut a3, mut a4, mut a5) =
                (vec![0u8; n], vec![0u8; n], vec![0u8; n], vec![0u8; n]);
            let (mut b, mut b2) = (vec![0u64; n], vec![0u8; n]);
            pool.install(|| {
                phase_pairs(
                    (&mut a, &mut a2, &mut a3, &mut a4, &mut a5),
                    37,
                    (&mut b, &mut b2),
                    53,
                    &stages,
                    |(a, _, _, _, _), r, (b, _), k| {
                        for (x, i) in b.iter_mut().zip(r) {
                            *x = a[i] + a[(i + 1) % n] + k as u64;
                        }
                    },
                    |(b, _), r, (a, _, _, _, _), _| {
                        for (x, i) in a.iter_mut().zip(r) {
                            *x = b[i] ^ b[(i + n - 1) % n];
                        }
                    },
                )
            });
            assert_eq!(a, want, "{threads} threads");
            assert_eq!(b, want_b, "{threads} threads");
        }
    }

    #[test]
    fn the_second_phase_sees_all_of_the_first_on_any_thread_count() {
        // Phase 1 writes chunks of `b` from all of `a`; phase 2 writes chunks of `a` from all
        // of `b`. With the spin between them every element must see the whole of phase 1.
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let n = 10_000;
            let mut a: Vec<u64> = (0..n as u64).collect();
            let (mut a2, mut a3, mut a4, mut a5) =
                (vec![0u8; n], vec![0u8; n], vec![0u8; n], vec![0u8; n]);
            let (mut b, mut b2) = (vec![0u64; n / 2], vec![0u8; n / 2]);
            pool.install(|| {
                two_phases(
                    (&mut a, &mut a2, &mut a3, &mut a4, &mut a5),
                    n,
                    64,
                    (&mut b, &mut b2),
                    n / 2,
                    48,
                    |(a, _, _, _, _), r, (b, _)| {
                        for (k, x) in b.iter_mut().enumerate() {
                            let q = 2 * (r.start + k);
                            *x = a[q] + a[q + 1];
                        }
                    },
                    |(b, _), _, (a, _, _, _, _)| {
                        let sum: u64 = b.iter().sum();
                        a.iter_mut().for_each(|x| *x = sum);
                    },
                )
            });
            let total = (n as u64 - 1) * n as u64 / 2;
            assert!(a.iter().all(|&x| x == total), "{threads} threads");
        }
    }
}
