//! The terminal's progress bar.

use crate::progress::{CancelFlag, Progress};
use std::time::Instant;

/// The terminal's progress: a spinner or bar that appears once a run has taken a second, notices
/// as lines, and the Ctrl-C flag.
pub struct Bar {
    start: Instant,
    quiet: bool,
    cancel: CancelFlag,
    bar: std::sync::Mutex<Option<indicatif::ProgressBar>>,
}

impl Bar {
    /// A bar (hidden with `quiet`) watching `cancel`.
    pub fn new(quiet: bool, cancel: CancelFlag) -> Bar {
        Bar {
            start: Instant::now(),
            quiet,
            cancel,
            bar: std::sync::Mutex::new(None),
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(bar) = self.bar.lock().ok().and_then(|mut b| b.take()) {
            bar.finish_and_clear();
        }
    }
}

impl Progress for Bar {
    fn update(&self, what: &str, done: u64, total: u64, detail: &str) {
        if self.quiet || self.start.elapsed().as_secs_f64() < 1.0 {
            return;
        }
        let Ok(mut slot) = self.bar.lock() else {
            return;
        };
        let counted = what == "point";
        let bar = slot.get_or_insert_with(|| {
            let (bar, template) = if counted {
                (
                    indicatif::ProgressBar::new(total),
                    "sweep [{elapsed}] {bar:30} {pos}/{len} points, {msg}",
                )
            } else {
                (
                    indicatif::ProgressBar::new_spinner(),
                    "{spinner} solving [{elapsed}] {msg}",
                )
            };
            bar.set_style(
                indicatif::ProgressStyle::with_template(template)
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
            bar
        });
        if counted {
            bar.set_position(done);
        }
        bar.set_message(detail.to_string());
        bar.tick();
    }

    fn notice(&self, line: &str) {
        if !self.quiet {
            match self.bar.lock().ok().and_then(|b| b.clone()) {
                Some(bar) => bar.println(format!("phasedp: {line}")),
                None => eprintln!("phasedp: {line}"),
            }
        }
    }

    fn cancelled(&self) -> bool {
        self.cancel.is_cancelled()
    }
}
