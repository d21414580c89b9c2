//! The CPU march's threading runtime: persistent worker threads that share the value, policy
//! and rim arrays, rows claimed in blocks, a barrier per column (spinning, then sleeping), and
//! the bookkeeping that lets later passes skip nodes
//! whose sources did not change. The kernel they run, the twin of `shaders/march.wgsl`, is
//! [`super::march`].

use super::common::{column_index, first_positive, goal_values, value_change, NO_CONTROL};
use super::march::{half_step, MarchInputs, MarchState, Rim, HALF_NEGATIVE, HALF_POSITIVE};
use std::sync::atomic::{AtomicU32, Ordering};

/// Rows per block dealt to one march worker.
const ROW_BLOCK: u32 = 64;

/// The march's outputs, column-major.
#[derive(Clone, Debug)]
pub struct MarchOutput {
    /// Cost-to-go per node, s (+inf: goal unreachable).
    pub value: Vec<f32>,
    /// Index of the chosen control per node ([`NO_CONTROL`] where none).
    pub policy: Vec<u32>,
    /// The rim of every column.
    pub rims: Vec<Rim>,
    /// Passes over the whole grid (one positive and one negative half-pass each).
    pub passes: u32,
    /// Largest change of value in the last pass, s.
    pub residual: f32,
}

/// Raw views of the march's arrays shared by the worker threads.
///
/// Between two barriers, worker `w` writes only the rows it claimed of the current column (and worker 0
/// the column's rim, after every worker has read it); every read is of another column, of the
/// other half of this column, or of a rim not written in this phase.
struct Shared {
    value: *mut f32,
    policy: *mut u32,
    rims: *mut Rim,
    nd: usize,
}
// SAFETY: see the type's comment: accesses of different workers never overlap between barriers.
unsafe impl Sync for Shared {}

impl MarchState for Shared {
    fn value(&self, i: u32, j: u32) -> f32 {
        // SAFETY: in bounds (i < NT, j < ND), and not written concurrently (type comment).
        unsafe { *self.value.add(column_index(self.nd as u32, i, j)) }
    }
    fn column(&self, i: u32) -> &[f32] {
        // SAFETY: in bounds, and only the current column is written between barriers, never the
        // column a stage lands on (the trait's contract).
        unsafe { std::slice::from_raw_parts(self.value.add(i as usize * self.nd), self.nd) }
    }
    fn rim(&self, i: u32) -> Rim {
        // SAFETY: as above.
        unsafe { *self.rims.add(i as usize) }
    }
}

/// Runs the march to convergence on `threads` persistent workers with a barrier per column.
///
/// `value` comes in initialised (0 on goal nodes, +inf elsewhere) or warm from an earlier solve.
pub fn march(
    inputs: &MarchInputs,
    threads: usize,
    max_passes: u32,
    tolerance: f32,
    on_pass: &mut dyn FnMut(u32, f32) -> bool,
) -> MarchOutput {
    let nt = inputs.grid.nt;
    let nd = inputs.grid.nd;
    let n = nt as usize * nd as usize;
    let mut value = goal_values(inputs.grid, inputs.dp);
    let mut policy = vec![NO_CONTROL; n];
    let mut rims = vec![Rim::UNREACHED; nt as usize];
    let threads = threads.clamp(1, (nd as usize / 64).max(1));
    let shared = Shared {
        value: value.as_mut_ptr(),
        policy: policy.as_mut_ptr(),
        rims: rims.as_mut_ptr(),
        nd: nd as usize,
    };
    let barrier = SpinBarrier::new(threads);
    // The first row with θ̇ >= 0. Each half-column's rows are claimed by the workers in blocks
    // of ROW_BLOCK from a counter: the work per row varies (infeasible rows are cheap), and a
    // worker that loses its core for a while leaves its share to the others instead of holding
    // the column up.
    let first_positive = first_positive(inputs.grid);
    let claims: Vec<AtomicU32> = (0..2 * nt as usize).map(|_| AtomicU32::new(0)).collect();
    let claimed = |half: u32, column: u32| {
        let (start, end) = if half == HALF_POSITIVE {
            (first_positive, nd)
        } else {
            (0, first_positive)
        };
        let counter = &claims[(half * nt + column) as usize];
        let blocks = (end - start).div_ceil(ROW_BLOCK);
        std::iter::from_fn(move || {
            let b = counter.fetch_add(1, Ordering::Relaxed);
            (b < blocks).then_some(b)
        })
        .flat_map(move |b| start + b * ROW_BLOCK..(start + (b + 1) * ROW_BLOCK).min(end))
    };
    // What each worker changed in each (half, column) at its latest computation, for the shortcut
    // of later passes: a node whose sources did not change keeps its value.
    let changes = SharedChanges::new(2 * nt as usize * threads);
    let slot = |half: u32, column: u32, w: usize| {
        (half as usize * nt as usize + column as usize) * threads + w
    };
    let union = |half: u32, column: u32| {
        (0..threads).fold(Change::NONE, |acc, w| {
            acc.union(&changes.get(slot(half, column, w)))
        })
    };
    let dtheta = inputs.grid.theta_step;
    let cell = inputs.grid.theta_dot_step;
    let mut passes = 0;
    let mut residual = f32::INFINITY;
    while passes < max_passes && residual > tolerance {
        passes += 1;
        let first_pass = passes == 1;
        for claim in &claims {
            claim.store(0, Ordering::Relaxed);
        }
        let residuals: Vec<f32> = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..threads)
                .map(|w| {
                    let (shared, barrier, claimed, changes) =
                        (&shared, &barrier, &claimed, &changes);
                    let (slot, union) = (&slot, &union);
                    scope.spawn(move || {
                        let _guard = AbandonOnPanic(barrier);
                        let mut residual = 0.0f32;
                        for half in [HALF_POSITIVE, HALF_NEGATIVE] {
                            let other = 1 - half;
                            let columns: Box<dyn Iterator<Item = u32>> = if half == HALF_POSITIVE {
                                Box::new((0..nt).rev())
                            } else {
                                Box::new(0..nt)
                            };
                            for column in columns {
                                let step = half_step(column, half, first_positive, nd);
                                let old_rim = shared.rim(column);
                                let rim = inputs.column_rim(shared, column, half, &old_rim);
                                let source = if half == HALF_POSITIVE {
                                    column + 1
                                } else {
                                    column.wrapping_sub(1)
                                };
                                let landing = if source < nt {
                                    union(half, source)
                                } else {
                                    Change::NONE
                                };
                                let mirror = union(other, column);
                                let rim_changed =
                                    bytemuck::bytes_of(&rim) != bytemuck::bytes_of(&old_rim);
                                // A landing column's rim reaches every node; this column's own rim and
                                // the mirror half reach only nodes whose motion can reverse.
                                let everything = first_pass || landing.rim;
                                let mirror_all = rim_changed || mirror.rim;
                                barrier.wait();
                                let unchanged = |_j: u32, v0: f32, lower: f32, upper: f32| {
                                    if everything {
                                        return false;
                                    }
                                    if lower.is_nan() {
                                        return true; // infeasible: +inf whatever changed
                                    }
                                    // The velocities the K controls land at, and whether one reverses.
                                    let sign = if half == HALF_POSITIVE { 1.0 } else { -1.0 };
                                    let (brake, push) = if half == HALF_POSITIVE {
                                        (lower, upper)
                                    } else {
                                        (upper, lower)
                                    };
                                    let slow = v0 * v0 + sign * 2.0 * brake * dtheta;
                                    let fast = v0 * v0 + sign * 2.0 * push * dtheta;
                                    let (a, b) = (slow.max(0.0).sqrt(), fast.max(0.0).sqrt());
                                    let (lo, hi) = if half == HALF_POSITIVE {
                                        (a, b)
                                    } else {
                                        (-b, -a)
                                    };
                                    let lands_on_change =
                                        fast >= 0.0 && landing.meets(lo - cell, hi + cell);
                                    let reverses_on_change = slow < 0.0
                                        && (mirror_all || mirror.meets(-v0 - cell, -v0 + cell));
                                    !(lands_on_change || reverses_on_change)
                                };
                                let mut change = Change {
                                    rim: rim_changed,
                                    ..Change::NONE
                                };
                                inputs.march_column(
                                    shared,
                                    &step,
                                    &rim,
                                    claimed(half, column),
                                    unchanged,
                                    |j, v, p, old| {
                                        let k = column_index(nd, column, j);
                                        // SAFETY: row j is this worker's own (type comment).
                                        unsafe {
                                            *shared.value.add(k) = v;
                                            *shared.policy.add(k) = p;
                                        }
                                        if old != v {
                                            residual = residual.max(value_change(old, v));
                                            change.add(inputs.theta_dot(j));
                                        }
                                    },
                                );
                                changes.set(slot(half, column, w), change);
                                if w == 0 {
                                    // SAFETY: no worker reads this rim until the next barrier.
                                    unsafe { *shared.rims.add(column as usize) = rim };
                                }
                                barrier.wait();
                            }
                        }
                        residual
                    })
                })
                .collect();
            workers
                .into_iter()
                .map(|h| h.join().expect("march worker panicked"))
                .collect()
        });
        residual = residuals.into_iter().fold(0.0, f32::max);
        if !on_pass(passes, residual) {
            break;
        }
    }
    MarchOutput {
        value,
        policy,
        rims,
        passes,
        residual,
    }
}

/// The θ̇ range of nodes whose value changed in one worker's part of a half-column, and whether
/// the column's rim changed.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Change {
    lo: f32,
    hi: f32,
    rim: bool,
}

impl Change {
    const NONE: Change = Change {
        lo: f32::INFINITY,
        hi: f32::NEG_INFINITY,
        rim: false,
    };

    fn add(&mut self, v: f32) {
        self.lo = self.lo.min(v);
        self.hi = self.hi.max(v);
    }

    fn union(&self, other: &Change) -> Change {
        Change {
            lo: self.lo.min(other.lo),
            hi: self.hi.max(other.hi),
            rim: self.rim || other.rim,
        }
    }

    /// Whether a changed node lies in `[a, b]`.
    fn meets(&self, a: f32, b: f32) -> bool {
        self.lo <= b && self.hi >= a
    }
}

/// One [`Change`] slot per (half, column, worker), each written by its worker only.
struct SharedChanges(Vec<std::sync::Mutex<Change>>);

impl SharedChanges {
    fn new(n: usize) -> Self {
        SharedChanges(
            (0..n)
                .map(|_| std::sync::Mutex::new(Change::NONE))
                .collect(),
        )
    }
    fn get(&self, k: usize) -> Change {
        *self.0[k].lock().unwrap_or_else(|e| e.into_inner())
    }
    fn set(&self, k: usize, c: Change) {
        *self.0[k].lock().unwrap_or_else(|e| e.into_inner()) = c;
    }
}

/// A barrier that spins first and then sleeps: the march meets it twice per column, thousands of
/// times per solve, and a futex sleep and wake-up costs as much as a column's work, so a waiter
/// spins while the others are about to arrive; but on a busy machine a spinning waiter takes the
/// core that the worker it waits for needs, so after a short spin it sleeps on a condition
/// variable until the last worker arrives.
struct SpinBarrier {
    threads: usize,
    arrived: std::sync::atomic::AtomicUsize,
    generation: std::sync::atomic::AtomicUsize,
    /// Waiters asleep on `wake` (the last arriver takes the lock only when there are any).
    sleepers: std::sync::atomic::AtomicUsize,
    lock: std::sync::Mutex<()>,
    wake: std::sync::Condvar,
    /// Set when a worker panics, so the others stop waiting for it instead of spinning forever.
    abandoned: std::sync::atomic::AtomicBool,
}

/// Spins before a waiter sleeps (a few microseconds).
const SPINS_BEFORE_SLEEP: u32 = 1 << 12;

/// Marks the barrier abandoned if its worker unwinds.
struct AbandonOnPanic<'a>(&'a SpinBarrier);

impl Drop for AbandonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0
                .abandoned
                .store(true, std::sync::atomic::Ordering::Release);
            let _guard = self.0.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.0.wake.notify_all();
        }
    }
}

impl SpinBarrier {
    fn new(threads: usize) -> Self {
        SpinBarrier {
            threads,
            arrived: 0.into(),
            generation: 0.into(),
            sleepers: 0.into(),
            lock: std::sync::Mutex::new(()),
            wake: std::sync::Condvar::new(),
            abandoned: false.into(),
        }
    }

    fn wait(&self) {
        use std::sync::atomic::Ordering::{AcqRel, Acquire, Release, SeqCst};
        let generation = self.generation.load(Acquire);
        if self.arrived.fetch_add(1, AcqRel) + 1 == self.threads {
            self.arrived.store(0, Release);
            self.generation.fetch_add(1, SeqCst);
            if self.sleepers.load(SeqCst) > 0 {
                let _guard = self.lock.lock().unwrap_or_else(|e| e.into_inner());
                self.wake.notify_all();
            }
            return;
        }
        for _ in 0..SPINS_BEFORE_SLEEP {
            if self.generation.load(Acquire) != generation {
                return;
            }
            std::hint::spin_loop();
        }
        let mut guard = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        self.sleepers.fetch_add(1, SeqCst);
        // The generation is checked under the lock the last arriver notifies under: no lost
        // wake-up.
        while self.generation.load(SeqCst) == generation {
            assert!(
                !self.abandoned.load(Acquire),
                "another march worker panicked"
            );
            guard = self.wake.wait(guard).unwrap_or_else(|e| e.into_inner());
        }
        self.sleepers.fetch_sub(1, SeqCst);
        drop(guard);
    }
}
