//! Progress reports and cancellation: how a long job talks to whoever called it.
//!
//! Every job of [`crate::jobs`] takes a `&dyn Progress`. The library calls [`Progress::update`]
//! between passes (solves) or points (sweeps) and asks [`Progress::cancelled`] at the same places;
//! a job that finds itself cancelled stops there and returns [`crate::Error::Cancelled`]. The CLI
//! passes a terminal bar and a Ctrl-C flag, a server or a Python binding its own.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Receives progress and answers whether to stop. Every method has a do-nothing default.
pub trait Progress: Sync {
    /// `done` of `total` units of `what` are finished (`total` is 0 when it is not known in
    /// advance, as for the passes of a solve that runs to convergence); `detail` is a short line
    /// for a person, e.g. `residual 3.1e-5 s`.
    fn update(&self, what: &str, done: u64, total: u64, detail: &str) {
        let _ = (what, done, total, detail);
    }

    /// A one-line notice for a person (for example: the GPU cannot take the grid, the CPU runs it).
    fn notice(&self, line: &str) {
        let _ = line;
    }

    /// Whether the caller wants the job to stop at the next pass or point.
    fn cancelled(&self) -> bool {
        false
    }
}

/// Reports nothing and never cancels.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Progress for Silent {}

/// A cancellation flag that can be shared with another thread or a signal handler.
#[derive(Clone, Debug, Default)]
pub struct CancelFlag(Arc<AtomicBool>);

impl CancelFlag {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks every job that watches this flag to stop.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether [`CancelFlag::cancel`] was called.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl Progress for CancelFlag {
    fn cancelled(&self) -> bool {
        self.is_cancelled()
    }
}
