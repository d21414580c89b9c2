//! The controllable simulation without a server: under constant β its palm moves as the
//! nullspace family's member of that fraction (to 1 µm) (an independent construction of the same motion),
//! and under random β the block stays rolling on the plan to the goal on random scenarios.

mod common;

use phasedp::model::tipping::family::{self, Schedule};
use phasedp::model::tipping::live::{ContactMode, Live, TRACKING_TOLERANCE_RAD};
use phasedp::model::tipping::plan::{self, DurationError};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use rand::Rng;

#[test]
fn constant_beta_moves_the_palm_as_the_family_member_does() {
    let s = Scenario::default();
    for factor in [None, Some(1.5)] {
        for fraction in [0.0, 0.5, 1.0] {
            let mut live = Live::start(&s, None, factor).unwrap();
            live.set_beta(fraction).unwrap();
            let model = TippingModel::new(&s);
            let member = family::member(&model, live.plan(), &Schedule::Constant(fraction), "m");
            let mut worst: f64 = 0.0;
            // Compare at every member knot the simulation lands on.
            for knot in member.knots.iter().step_by(97) {
                live.advance(knot.t - live.time());
                let snap = live.snapshot();
                if (snap.t - knot.t).abs() < 1e-12 {
                    let d = glam::DVec2::from(snap.palm) - knot.palm;
                    worst = worst.max(d.length());
                }
            }
            live.advance(10.0);
            let end = member.knots.last().unwrap();
            let snap = live.snapshot();
            let d = (glam::DVec2::from(snap.palm) - end.palm).length();
            println!("{factor:?} β {fraction}: palm off the member's by {worst:.2e} m on the way, {d:.2e} m at the end");
            // The simulation's steps skip samples where the acceleration is within
            // ACCEL_TOLERANCE (1e-3 m/s²) of straight: about 1e-7 m over a plan.
            assert!(
                d < 1e-6 && worst < 1e-6,
                "{factor:?} {fraction}: {d} m, {worst} m"
            );
            assert!(live.finished().unwrap().reached_goal);
        }
    }
}

#[test]
fn random_beta_keeps_random_blocks_rolling_on_the_plan() {
    let mut rng = common::rng();
    let mut scenarios = vec![Scenario::default()];
    while scenarios.len() < 7 {
        let s = common::random_scenario(&mut rng);
        if common::bang_bang_optimum(&s).is_some() {
            scenarios.push(s);
        }
    }
    for s in &scenarios {
        for factor in [None, Some(slowed_factor(s, 1.6))] {
            let start = Live::start(s, None, factor).unwrap();
            for _ in 0..3 {
                let mut live = start.clone();
                while live.finished().is_none() {
                    live.set_beta(rng.random_range(0.0..=1.0)).unwrap();
                    live.advance(rng.random_range(1e-4..0.02));
                    assert_eq!(live.snapshot().mode, ContactMode::Rolling);
                }
                let snap = live.snapshot();
                let finish = live.finished().unwrap();
                assert!(finish.reached_goal, "{factor:?}: {finish:?} on {s:?}");
                assert!(snap.max_theta_error < TRACKING_TOLERANCE_RAD);
                assert!(snap.max_slip_speed < phasedp::model::tipping::physics::SLIP_DETECT);
            }
        }
    }
}

/// `wanted` × T*, or, where rolling contact allows no plan that slow (a block that cannot cruise
/// slowly near standing), halfway between T* and the longest plan there is.
fn slowed_factor(s: &Scenario, wanted: f64) -> f64 {
    let model = TippingModel::new(s);
    let optimum = plan::time_optimal(&model, s).unwrap().duration();
    match plan::with_duration(&model, s, wanted * optimum) {
        Ok(_) => wanted,
        Err(DurationError::BeyondReach { longest, .. }) => {
            println!("{wanted} T* is beyond reach; {longest} s is the longest plan");
            0.5 * (1.0 + longest / optimum)
        }
        Err(e) => panic!("{e} on {s:?}"),
    }
}
