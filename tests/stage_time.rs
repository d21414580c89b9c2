//! The march's stage kinematics against direct integration: a push that follows a rising bound
//! (`follow_stage`, `rising_stage_time`) lands where its mean lands and takes at least the time
//! the block takes (integrated in f64 by the midpoint rule on a fine partition), by at most
//! about `rise dθ / 4 v_m²` of it; where the tangents meet below rest, the stage holds the brake.

use phasedp::solver::cpu::common::{follow_stage, march_stage, rising_stage_time, tangents_hold};

/// `∫ dθ / v` for a push rising linearly in θ from `push − rise` to `push + rise`, in f64.
fn integrated(dtheta: f64, speed0: f64, push: f64, rise: f64) -> f64 {
    let n = 400_000;
    let h = dtheta / n as f64;
    (0..n)
        .map(|k| {
            let x = (k as f64 + 0.5) * h;
            // v² = v0² + 2 ∫ a: the push's integral in closed form.
            let v2 = speed0 * speed0 + 2.0 * (push - rise) * x + 2.0 * rise * x * x / dtheta;
            h / v2.sqrt()
        })
        .sum()
}

#[test]
fn a_push_that_follows_a_rising_bound_takes_at_least_its_time() {
    // (dθ, speed0, push, rise): fast, slow, braking towards rest, a tangent at rest, a push.
    let cases = [
        (3e-3f32, 1.0f32, -2.0f32, 0.1f32),
        (3e-3, 0.1, -1.0, 0.5),
        (3e-3, 0.05, -0.3, 0.6),
        (6e-3, 0.08, -0.5, 0.45),
        (1e-3, 2.0, 5.0, 0.01),
        (1.5e-3, 0.3, -20.0, 9.0),
        // v² a perfect square (it would touch 0 beyond the stage), and a push from near rest.
        (2e-3, 0.5, -40.0, 10.0),
        (2e-3, 0.05, 0.5, 1.0),
    ];
    let mut tight = 0;
    for (dtheta, speed0, push, rise) in cases {
        let speed1 = (speed0 * speed0 + 2.0 * push * dtheta).sqrt();
        let middle = speed0 * speed0 + (push - rise) * dtheta;
        if middle <= 0.0 {
            continue;
        }
        let t = rising_stage_time(dtheta, speed0, speed1, push, rise) as f64;
        let exact = integrated(dtheta as f64, speed0 as f64, push as f64, rise as f64);
        let slack = (rise * dtheta / (2.0 * middle)) as f64;
        println!("{dtheta} {speed0} {push} {rise}: {t} against {exact} (v_m² {middle})");
        // From above, by at most about the tangents' error at the middle.
        assert!(tangents_hold(dtheta, speed0, push, rise));
        assert!(t >= exact * (1.0 - 1e-6), "{t} < {exact}");
        assert!(
            t <= exact * (1.0 + slack + 1e-6),
            "{t} > {exact} by more than {slack}"
        );
        tight += usize::from(slack < 0.01);
    }
    assert!(tight >= 2, "{tight}");
}

#[test]
fn follow_stage_lands_as_the_mean_and_holds_the_brake_where_it_would_reverse() {
    let dtheta = 2e-3;
    // Moving right, braking with u below the end's brake: the landing of u, a longer time.
    let (held, land) = follow_stage(2.0, -40.0, -39.0, dtheta);
    let constant = march_stage(2.0, -40.0, dtheta);
    assert_eq!(held, -40.0);
    assert_eq!((land.dcol, land.v1), (constant.dcol, constant.v1));
    assert!(land.time > constant.time);
    // Moving left, the brake is U: a push above the end's U follows it.
    let (held, land) = follow_stage(-2.0, 40.0, 39.0, dtheta);
    let constant = march_stage(-2.0, 40.0, dtheta);
    assert_eq!(held, 40.0);
    assert_eq!((land.dcol, land.v1), (constant.dcol, constant.v1));
    assert!(land.time > constant.time);
    // A control that would reverse, or whose tangents meet below rest, holds the end's brake.
    // (From 0.21 rad/s, −10 lands at 0.06 rad/s, but the push would start at −25: v_m² < 0.)
    for (v0, u, brake) in [(0.1, -40.0, -30.0), (0.21, -10.0, 5.0)] {
        let (held, land) = follow_stage(v0, u, brake, dtheta);
        assert_eq!(held, brake);
        assert_eq!(land, march_stage(v0, brake, dtheta));
    }
    // No brake followed (NaN) or a control at or above it: the constant stage.
    for (u, brake) in [(-40.0, f32::NAN), (-20.0, -30.0)] {
        assert_eq!(
            follow_stage(0.5, u, brake, dtheta),
            (u, march_stage(0.5, u, dtheta))
        );
    }
}
