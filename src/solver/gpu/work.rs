//! What the GPU did for a job, counted on the job's thread: summary.json's `"gpu"` object.
//!
//! Every upload, dispatch and read-back of the stages is counted here as it is encoded, so the
//! figures are the work the job asked of the device (a job runs its GPU stages on its own thread:
//! the CLI's, or one blocking task of the server).

use serde::Serialize;
use std::cell::Cell;

/// The `"gpu"` object of summary.json.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GpuWork {
    /// Compute dispatches encoded.
    pub dispatches: u64,
    /// Solver passes (march passes, value-iteration sweeps) over all solves of the job.
    pub passes: u64,
    /// How many pieces the largest field was split into (1 when it fits one binding).
    pub bands: u64,
    /// Bytes written to the device (buffer contents and queue writes).
    pub bytes_uploaded: u64,
    /// Bytes copied back to the host.
    pub bytes_read_back: u64,
}

thread_local! {
    static WORK: Cell<GpuWork> = const { Cell::new(GpuWork {
        dispatches: 0,
        passes: 0,
        bands: 0,
        bytes_uploaded: 0,
        bytes_read_back: 0,
    }) };
}

fn update(f: impl FnOnce(&mut GpuWork)) {
    WORK.with(|w| {
        let mut work = w.get();
        f(&mut work);
        w.set(work);
    });
}

thread_local! {
    static DEPTH: Cell<u32> = const { Cell::new(0) };
}

/// Counting for one job: the outermost job on a thread starts from zero (a job that runs
/// another, a sweep its solves, counts them as its own); ends when dropped.
#[derive(Debug)]
pub struct Job(());

/// Starts counting a job on this thread (afresh unless it runs inside another).
pub fn begin() -> Job {
    DEPTH.with(|d| {
        if d.get() == 0 {
            WORK.with(|w| w.set(GpuWork::default()));
        }
        d.set(d.get() + 1);
    });
    Job(())
}

impl Drop for Job {
    fn drop(&mut self) {
        DEPTH.with(|d| d.set(d.get().saturating_sub(1)));
    }
}

/// What this thread has counted since its outermost [`begin`].
pub fn current() -> GpuWork {
    WORK.with(|w| w.get())
}

/// `n` dispatches.
pub fn dispatched(n: u64) {
    update(|w| w.dispatches += n);
}

/// `n` solver passes.
pub fn passed(n: u64) {
    update(|w| w.passes += n);
}

/// A field split into `n` bands.
pub fn banded(n: u64) {
    update(|w| w.bands = w.bands.max(n));
}

/// `bytes` uploaded.
pub fn uploaded(bytes: u64) {
    update(|w| w.bytes_uploaded += bytes);
}

/// `bytes` read back.
pub fn read_back(bytes: u64) {
    update(|w| w.bytes_read_back += bytes);
}
