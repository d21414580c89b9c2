//! The times of a profile's samples: each step's `∫ ds / ṡ`.

use super::check::{cubic_hermite, window_x_for_time};
use super::ProfileSample;

/// Gauss–Legendre nodes and weights on [0, 1], four points.
const GAUSS: [(f64, f64); 4] = [
    (0.069_431_844_202_973_71, 0.173_927_422_568_726_93),
    (0.330_009_478_207_571_87, 0.326_072_577_431_273_07),
    (0.669_990_521_792_428_1, 0.326_072_577_431_273_07),
    (0.930_568_155_797_026_3, 0.173_927_422_568_726_93),
];

/// The time of a step of length `h` from `x0 = ṡ²` to `x1` with accelerations `a0`, `a1` at its
/// ends: `∫ ds / ṡ` over the cubic Hermite of `x` (slopes `2 s̈`), by four-point Gauss–Legendre;
/// where one end is much slower the variable is `w = z²` from that end, so that the `1 / √x` of
/// a start or stop at rest is integrated exactly (`x ≈ c·w` there).
pub fn step_time(h: f64, x0: f64, x1: f64, a0: f64, a1: f64) -> f64 {
    let (m0, m1) = (2.0 * a0 * h, 2.0 * a1 * h);
    let x = |w: f64| {
        let [h00, h10, h01, h11] = cubic_hermite(w);
        h00 * x0 + h10 * m0 + h01 * x1 + h11 * m1
    };
    time_over(h, x0, x1, x)
}

/// `∫ ds / ṡ` over a step of length `h` from `x0 = ṡ²` to `x1`, `x(w)` at the fraction `w` of
/// it, by four-point Gauss–Legendre; where one end is much slower the variable is `w = z²`
/// from that end, so that the `1 / √x` of a start or stop at rest is integrated exactly
/// (`x ≈ c·w` there).
fn time_over(h: f64, x0: f64, x1: f64, x: impl Fn(f64) -> f64) -> f64 {
    let x = |w: f64| x(w).max(0.0);
    let integral = if x0 < 0.25 * x1 {
        GAUSS
            .iter()
            .map(|&(z, weight)| weight * 2.0 * z / x(z * z).sqrt())
            .sum::<f64>()
    } else if x1 < 0.25 * x0 {
        GAUSS
            .iter()
            .map(|&(z, weight)| weight * 2.0 * z / x(1.0 - z * z).sqrt())
            .sum::<f64>()
    } else {
        GAUSS
            .iter()
            .map(|&(w, weight)| weight / x(w).sqrt())
            .sum::<f64>()
    };
    h * integral
}

/// Each sample's time from the start: the time of each window before it, over the quintic of
/// `ṡ²` through its ends ([`window_x_for_time`]).
pub(super) fn set_times(samples: &mut [ProfileSample]) {
    let mut t = 0.0;
    for q in 0..samples.len() {
        if q > 0 {
            let (p, r) = (samples[q - 1], samples[q]);
            let h = r.s - p.s;
            if h > 0.0 {
                let (x0, x1) = (p.sdot * p.sdot, r.sdot * r.sdot);
                t += time_over(h, x0, x1, |w| window_x_for_time(&p, &r, w));
            }
        }
        samples[q].t = t;
    }
}
