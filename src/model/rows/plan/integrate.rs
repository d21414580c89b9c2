//! The envelopes' integration along `s` in `x = ṡ²`: RK4 with step doubling, its stages held at
//! the maximum velocity curve where they leave the cone; a free step vouched for by RK4's
//! embedded estimate where the rows allow it.

use super::{Arc, RowTable, MAX_DEPTH, STEP_TOLERANCE};

impl RowTable<'_> {
    /// One RK4 step of `h` (negative: backwards) from `(s, x)` on `edge`: with `held`, each
    /// stage's state held at the maximum velocity curve (the slope defined, and continuous, up
    /// to and along the curve); without, None where a stage leaves the cone.
    pub(super) fn rk4(&self, s: f64, x: f64, h: f64, edge: Arc, held: bool) -> Option<f64> {
        let k1 = self.stage_slope(s, x, edge, held)?;
        self.rk4_from(s, x, k1, h, edge, held)
    }

    /// The slope of an RK4 stage at `(s, x)` on `edge`: held at the curve, or free.
    fn stage_slope(&self, s: f64, x: f64, edge: Arc, held: bool) -> Option<f64> {
        if held {
            self.slope(s, x, edge)
        } else {
            self.free_slope(s, x, edge)
        }
    }

    /// [`RowTable::rk4`] with its first stage's slope `k1` given.
    fn rk4_from(&self, s: f64, x: f64, k1: f64, h: f64, edge: Arc, held: bool) -> Option<f64> {
        let slope = |s: f64, x: f64| self.stage_slope(s, x, edge, held);
        let k2 = slope(s + h / 2.0, x + h / 2.0 * k1)?;
        let k3 = slope(s + h / 2.0, x + h / 2.0 * k2)?;
        let k4 = slope(s + h, x + h * k3)?;
        Some(x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    }

    /// A step of `h` on `edge`, held at the maximum velocity curve after, by RK4 with step
    /// doubling: one step against two half steps, halved until they agree to
    /// [`STEP_TOLERANCE`] (at most [`MAX_DEPTH`] times), its stages free while they stay
    /// inside the cone; where one leaves it (the state at or across the curve) every stage is
    /// held, so that a cone that changes fast along the step (near a zero-inertia point) is
    /// seen by the step's own stages.
    pub(super) fn step(&self, s: f64, x: f64, h: f64, edge: Arc, depth: u32) -> Option<f64> {
        // The two estimates, each held at the curve at the step's end.
        // The whole step and the first half share their first stage, and the second half's
        // first stage is the cone at the held middle.
        let attempt = |held: bool| {
            let k1 = self.stage_slope(s, x, edge, held)?;
            let whole = self.held(s + h, self.rk4_from(s, x, k1, h, edge, held)?)?;
            let middle = self.rk4_from(s, x, k1, h / 2.0, edge, held)?;
            let (half, (lower, upper)) = self.held_with(s + h / 2.0, middle)?;
            let k1_half = 2.0
                * if edge == Arc::Accelerate {
                    upper
                } else {
                    lower
                };
            let halves = self.rk4_from(s + h / 2.0, half, k1_half, h / 2.0, edge, held)?;
            Some((whole, self.held(s + h, halves)?))
        };
        // Held stages follow the curve exactly while the state rides it. A step that starts on
        // the curve and leaves it (ends below it, or on it where the free arc would leave it at
        // once) is split, so that where the arc departs (2L or 2U = the curve's slope) is found
        // to 2^-MAX_DEPTH of the step: held stages ride on past that point, and the arc from
        // there is another one, which step doubling does not see, both estimates riding (path
        // 80 of `toppra_compare.py --success`: 4e-6 in ṡ at the next step point).
        let on_curve = |s: f64, x: f64| self.bounds_x(s, x * (1.0 + 1e-9) + 1e-15).is_none();
        let (whole, halves) = match attempt(false) {
            Some(pair) => pair,
            None => {
                // Riding the curve: from a state on it, an arc that the cone still pushes off
                // the curve at the step's middle and end follows it over the step (the held
                // stages' own result, in one closed-form curve point).
                if on_curve(s, x) {
                    let top = self.sdot_range[1].max(0.0).powi(2);
                    let ride = |s: f64| {
                        let x = self.limit_x(s).filter(|&x| x < top)?;
                        self.rk4(s, x, h / 16.0, edge, false).is_none().then_some(x)
                    };
                    if let (Some(_), Some(end)) = (ride(s + h / 2.0), ride(s + h)) {
                        return Some(end);
                    }
                }
                let end = attempt(true)?.1;
                let leaves = on_curve(s, x)
                    && (!on_curve(s + h, end)
                        || self.rk4(s + h, end, h / 16.0, edge, false).is_some());
                if depth >= MAX_DEPTH || !leaves {
                    return Some(end);
                }
                let m = self.step(s, x, h / 2.0, edge, depth + 1)?;
                return self.step(s + h / 2.0, m, h / 2.0, edge, depth + 1);
            }
        };
        if (whole - halves).abs() <= STEP_TOLERANCE * (1.0 + halves.abs()) || depth >= MAX_DEPTH {
            return Some(halves);
        }
        let m = self.step(s, x, h / 2.0, edge, depth + 1)?;
        self.step(s + h / 2.0, m, h / 2.0, edge, depth + 1)
    }

    /// A step of `h` from `(s, x)` on `edge` to the middle of a window (a refined sample's),
    /// where `guess` is the middle's `x` by the cubic through the window's ends (their `x` and
    /// slopes `2 s̈`, its error of the fourth order in the window): one free RK4 step that
    /// lands on the guess to [`STEP_TOLERANCE`] is vouched for by it (two estimates of their
    /// own agree), 4 cone evaluations in place of step doubling's 13; elsewhere
    /// [`RowTable::step`].
    pub(super) fn step_into(&self, s: f64, x: f64, h: f64, guess: f64, edge: Arc) -> Option<f64> {
        let vouched = || {
            let end = self.rk4(s, x, h, edge, false)?;
            ((end - guess).abs() <= STEP_TOLERANCE * (1.0 + end.abs())).then_some(end)
        };
        vouched().or_else(|| self.step(s, x, h, edge, 0))
    }

    /// The envelope from `x0` at `points[0]` along `points` (forward on `U`, or backward on `L`
    /// over the points reversed); NaN from where no state is left (a velocity fallen to zero
    /// with the cone pushing it lower, or a state outside the cone at rest).
    pub(super) fn envelope(&self, points: &[f64], x0: f64, edge: Arc) -> Vec<f64> {
        let mut out = vec![f64::NAN; points.len()];
        let Some(mut x) = self.held(points[0], x0) else {
            return out;
        };
        out[0] = x;
        // The arc's slope and binding row at the point reached, where its last step was free.
        let mut carried: Option<(f64, Option<usize>)> = None;
        for q in 1..points.len() {
            let (s, h) = (points[q - 1], points[q] - points[q - 1]);
            let fast = self.free_step(s, x, h, edge, carried);
            carried = fast.map(|(_, at_end)| at_end);
            let next = match fast
                .map(|(end, _)| end)
                .or_else(|| self.step(s, x, h, edge, 0))
            {
                Some(next) => next,
                None => return out,
            };
            x = next;
            out[q] = x;
        }
        out
    }

    /// One free RK4 step of `h` from `(s, x)` on `edge` (its first slope and binding row
    /// `carried` from the step before, where there was one), where it is vouched for: every
    /// stage inside the cone, the end too, the embedded third-order estimate (the same stages
    /// and the end's slope, weights 1/6, 1/3, 1/3, 0, 1/6) within [`STEP_TOLERANCE`] of it, and
    /// one row binding at both ends (a change of row inside the step bends the slope where no
    /// stage sees it when the rows do not depend on ṡ). 4 cone evaluations and 2 binding rows in
    /// place of step doubling's 13; the end's `x`, its slope and its binding row.
    pub(super) fn free_step(
        &self,
        s: f64,
        x: f64,
        h: f64,
        edge: Arc,
        carried: Option<(f64, Option<usize>)>,
    ) -> Option<(f64, (f64, Option<usize>))> {
        let (k1, row) = match carried {
            Some(pair) => pair,
            None => (self.free_slope(s, x, edge)?, self.binding_row(s, x, edge)),
        };
        let k2 = self.free_slope(s + h / 2.0, x + h / 2.0 * k1, edge)?;
        let k3 = self.free_slope(s + h / 2.0, x + h / 2.0 * k2, edge)?;
        let k4 = self.free_slope(s + h, x + h * k3, edge)?;
        let end = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        let k5 = self.free_slope(s + h, end, edge)?;
        let estimate = (h / 6.0 * (k4 - k5)).abs();
        if estimate > STEP_TOLERANCE * (1.0 + end.abs()) {
            return None;
        }
        let row_end = self.binding_row(s + h, end, edge);
        (row_end == row && row.is_some()).then_some((end, (k5, row_end)))
    }
}
