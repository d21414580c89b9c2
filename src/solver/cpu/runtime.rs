//! The CPU march's threading runtime: persistent worker threads that share the value, policy
//! and rim arrays, a barrier per column, and the bookkeeping that lets later passes skip nodes
//! whose sources did not change. The kernel they run, the twin of `shaders/march.wgsl`, is
//! [`super::march`].

use super::common::{column_index, first_positive, goal_values, value_change, NO_CONTROL};
use super::march::{half_step, MarchInputs, MarchState, Rim, HALF_NEGATIVE, HALF_POSITIVE};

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
    /// Whether the march went on with one worker after slow barrier waits ([`march_with`]).
    pub went_solo: bool,
    /// Whether `stop` ended it within a pass ([`march_with`]).
    pub stopped: bool,
}

/// Raw views of the march's arrays shared by the worker threads.
///
/// Between two barriers, worker `w` writes only its own rows of the current column (and worker 0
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

/// A barrier wait this long means a worker had lost its core (a scheduler's quantum, where a
/// column's work takes microseconds on a quiet machine).
pub const SLOW_WAIT: std::time::Duration = std::time::Duration::from_micros(500);

/// After this many slow waits ([`SLOW_WAIT`]) in one solve the march goes on with one worker
/// ([`march_with`]).
pub const SOLO_AFTER_SLOW_WAITS: usize = 8;

/// Rows of a column per worker, at least, when the backend chooses the workers (an explicit
/// `threads` is taken as given): measured on 2 cores, one worker is as fast as two at 513² and
/// several times faster at 129² and 257² (a column there is microseconds of work; BENCHMARKS.md).
pub const MARCH_ROWS_PER_WORKER: usize = 384;

/// Within a pass the march asks whether to stop once every this many columns (a column takes
/// microseconds to a tenth of a millisecond; the question may take a lock, Python's GIL).
pub const STOP_POLL_COLUMNS: u32 = 64;

/// Runs the march to convergence on `threads` persistent workers with a barrier per column
/// ([`march_with`] with [`SOLO_AFTER_SLOW_WAITS`]).
pub fn march(
    inputs: &MarchInputs,
    threads: usize,
    max_passes: u32,
    tolerance: f32,
    on_pass: &mut dyn FnMut(u32, f32) -> bool,
) -> MarchOutput {
    march_with(
        inputs,
        threads,
        max_passes,
        tolerance,
        SOLO_AFTER_SLOW_WAITS,
        on_pass,
        &|| false,
    )
}

/// Runs the march to convergence on `threads` persistent workers with a barrier per column.
///
/// On a busy machine a worker that has lost its core holds every column up for a scheduler
/// quantum, twice a column: once `solo_after` barrier waits have each taken longer than
/// [`SLOW_WAIT`], the workers agree at the end of a column (the last to arrive decides) that
/// worker 0 goes on alone with every row, the others return, and later passes run one worker
/// with no barrier. The values do not depend on who computes a node: they are the same bit for
/// bit (tested with `solo_after` 0 and with starved workers).
///
/// `stop` is asked by worker 0 every [`STOP_POLL_COLUMNS`] columns; when it says yes the workers
/// agree at that column's end to return, and the output says `stopped` (its values are a pass's
/// partial work: the caller discards them).
///
/// Long for a reason: the workers' whole protocol (two barrier waits a column, the shortcut's
/// bookkeeping, the solo decision) in one scoped closure, so the order of reads, writes and waits
/// can be checked in one place.
pub fn march_with(
    inputs: &MarchInputs,
    threads: usize,
    max_passes: u32,
    tolerance: f32,
    solo_after: usize,
    on_pass: &mut dyn FnMut(u32, f32) -> bool,
    stop: &(dyn Fn() -> bool + Sync),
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
    let barrier = SpinBarrier::new(threads, solo_after);
    // The first row with θ̇ >= 0. Each half's rows are dealt to the workers in blocks of
    // ROW_BLOCK, round robin: the work per row varies (infeasible rows are cheap), blocks balance it.
    let first_positive = first_positive(inputs.grid);
    let split = |half: u32, w: u32, workers: usize| {
        let (start, end) = if half == HALF_POSITIVE {
            (first_positive, nd)
        } else {
            (0, first_positive)
        };
        let stride = (ROW_BLOCK * workers as u32) as usize;
        (start + w * ROW_BLOCK..end)
            .step_by(stride)
            .flat_map(move |block| block..(block + ROW_BLOCK).min(end))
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
    while passes < max_passes && residual > tolerance && !barrier.is_stopped() {
        passes += 1;
        let first_pass = passes == 1;
        // One worker from the start once the march went solo.
        let workers = if barrier.is_solo() { 1 } else { threads };
        let residuals: Vec<f32> = std::thread::scope(|scope| {
            let workers: Vec<_> = (0..workers)
                .map(|w| {
                    let (shared, barrier, split, changes) = (&shared, &barrier, &split, &changes);
                    let (slot, union) = (&slot, &union);
                    scope.spawn(move || {
                        let _guard = AbandonOnPanic(barrier);
                        let mut residual = 0.0f32;
                        let mut solo = barrier.is_solo();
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
                                // Both halves of the landing column: a stage that lands within a cell of
                                // θ̇ = 0 is valued with the node at θ̇ = 0 (the positive half's) or
                                // the rim's value at rest (which both halves write), so the other
                                // half's changes count there (missing them left a leftward stage
                                // braking to nearly rest with a stale value); its rim, as a change
                                // at rest.
                                let landing = if source < nt {
                                    let beside = union(other, source);
                                    let mut at_rest = Change {
                                        rim: false,
                                        ..beside
                                    };
                                    if beside.rim {
                                        at_rest.add(0.0);
                                    }
                                    union(half, source).union(&at_rest)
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
                                // Nothing this column reads changed: not a node to visit.
                                let idle = !everything
                                    && !mirror_all
                                    && landing.is_empty()
                                    && mirror.is_empty();
                                if !solo {
                                    barrier.wait(false);
                                }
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
                                    split(half, w as u32, if solo { 1 } else { threads })
                                        .take(if idle { 0 } else { usize::MAX }),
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
                                if solo {
                                    // Every row's changes are worker 0's now.
                                    for other in 1..threads {
                                        changes.set(slot(half, column, other), Change::NONE);
                                    }
                                }
                                if w == 0 {
                                    // SAFETY: no worker reads this rim until the next barrier.
                                    unsafe { *shared.rims.add(column as usize) = rim };
                                    if column % STOP_POLL_COLUMNS == 0 && stop() {
                                        barrier.ask_to_stop();
                                    }
                                }
                                if solo && barrier.is_stopped() {
                                    return residual;
                                }
                                if !solo {
                                    solo = barrier.wait(true);
                                    if barrier.is_stopped() || (solo && w != 0) {
                                        return residual;
                                    }
                                }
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
        if barrier.is_stopped() || !on_pass(passes, residual) {
            break;
        }
    }
    MarchOutput {
        value,
        policy,
        rims,
        passes,
        residual,
        went_solo: threads > 1 && barrier.is_solo(),
        stopped: barrier.is_stopped(),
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

    /// Whether no node changed.
    fn is_empty(&self) -> bool {
        self.lo > self.hi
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

/// A barrier that spins (then yields) instead of sleeping: the march meets it twice per column,
/// thousands of times per solve, and a futex sleep and wake-up costs as much as a column's work.
/// It counts the waits that took longer than [`SLOW_WAIT`] and decides when the march goes solo.
struct SpinBarrier {
    threads: usize,
    arrived: std::sync::atomic::AtomicUsize,
    generation: std::sync::atomic::AtomicUsize,
    /// Set when a worker panics, so the others stop waiting for it instead of spinning forever.
    abandoned: std::sync::atomic::AtomicBool,
    /// Waits longer than [`SLOW_WAIT`] so far.
    slow_waits: std::sync::atomic::AtomicUsize,
    /// Go solo after this many slow waits.
    solo_after: usize,
    /// Set (by the last worker to arrive at a deciding wait) when the march goes on with worker
    /// 0 alone.
    solo: std::sync::atomic::AtomicBool,
    /// Set by worker 0 when its caller asks to stop.
    stop_asked: std::sync::atomic::AtomicBool,
    /// Set (as `solo`) when the workers agree to stop.
    stopped: std::sync::atomic::AtomicBool,
}

/// Marks the barrier abandoned if its worker unwinds.
struct AbandonOnPanic<'a>(&'a SpinBarrier);

impl Drop for AbandonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0
                .abandoned
                .store(true, std::sync::atomic::Ordering::Release);
        }
    }
}

impl SpinBarrier {
    fn new(threads: usize, solo_after: usize) -> Self {
        SpinBarrier {
            threads,
            arrived: 0.into(),
            generation: 0.into(),
            abandoned: false.into(),
            slow_waits: 0.into(),
            solo_after,
            solo: (threads == 1).into(),
            stop_asked: false.into(),
            stopped: false.into(),
        }
    }

    /// Worker 0's request to stop, decided at the next deciding wait (at once when solo).
    fn ask_to_stop(&self) {
        use std::sync::atomic::Ordering::Release;
        self.stop_asked.store(true, Release);
        if self.is_solo() {
            self.stopped.store(true, Release);
        }
    }

    fn is_stopped(&self) -> bool {
        self.stopped.load(std::sync::atomic::Ordering::Acquire)
    }

    fn is_solo(&self) -> bool {
        self.solo.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Waits for every worker. Where `decide`, the last to arrive sets the march solo once
    /// enough waits were slow, before it releases the others; returns whether the march is solo
    /// (the same answer to every worker of one wait).
    fn wait(&self, decide: bool) -> bool {
        use std::sync::atomic::Ordering::{AcqRel, Acquire, Release};
        let generation = self.generation.load(Acquire);
        if self.arrived.fetch_add(1, AcqRel) + 1 == self.threads {
            if decide && self.slow_waits.load(Acquire) >= self.solo_after {
                self.solo.store(true, Release);
            }
            if decide && self.stop_asked.load(Acquire) {
                self.stopped.store(true, Release);
            }
            self.arrived.store(0, Release);
            self.generation.fetch_add(1, Release);
            return self.is_solo();
        }
        let mut spins = 0u32;
        let mut yielding_since = None;
        while self.generation.load(Acquire) == generation {
            assert!(
                !self.abandoned.load(Acquire),
                "another march worker panicked"
            );
            if spins < 1 << 12 {
                std::hint::spin_loop();
                spins += 1;
            } else {
                yielding_since.get_or_insert_with(std::time::Instant::now);
                std::thread::yield_now();
            }
        }
        if yielding_since.is_some_and(|t| t.elapsed() > SLOW_WAIT) {
            self.slow_waits.fetch_add(1, AcqRel);
        }
        self.is_solo()
    }
}
