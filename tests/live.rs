//! The controllable simulation without a server, in closed loop: the palm commanded every
//! millisecond from the block's state, the body never restarted. Under constant and random β
//! the block stays rolling, near the plan, to the goal on random scenarios, where the same palm
//! motion replayed open loop (the family member of that β, an independent construction) drifts
//! away from the plan.

mod common;

use phasedp::model::tipping::family::{self, Schedule};
use phasedp::model::tipping::live::{ContactMode, TRACKING_TOLERANCE_RAD};
use phasedp::model::tipping::physics::{self, Body, SLIP_DETECT};
use phasedp::model::tipping::plan::{self, DurationError, Plan};
use phasedp::model::tipping::scenario::Scenario;
use phasedp::model::TippingModel;
use rand::Rng;

/// The canonical scenario and six random ones whose optimum is bang-bang, with the robot's
/// margins.
fn scenarios(rng: &mut impl Rng) -> Vec<Scenario> {
    let mut scenarios = vec![Scenario::default().for_robot()];
    while scenarios.len() < 7 {
        let s = common::random_scenario(rng).for_robot();
        if common::bang_bang_optimum(&s).is_some() {
            scenarios.push(s);
        }
    }
    scenarios
}

/// A push the plan does not know, rad/s, given halfway through the plan.
const PUSH: f64 = 0.02;

/// The largest `|θ − θ_plan(t)|` of the open-loop replay of the family member of `fraction`
/// (its knots' palm motion) from its knot at half the plan's duration, the body pushed there by
/// [`PUSH`] and never restarted, rad.
fn open_loop_drift(s: &Scenario, plan: &Plan, fraction: f64) -> f64 {
    let model = TippingModel::new(s);
    let mut member = family::member(&model, plan, &Schedule::Constant(fraction), "m");
    let half = member
        .knots
        .partition_point(|k| k.t < 0.5 * plan.duration());
    member.knots.drain(..half);
    let body = Body::new(s);
    let k0 = &member.knots[0];
    let pushed = physics::on_pivot(&body, k0.pivot, k0.pivot_vel, k0.theta, k0.theta_dot + PUSH);
    let replay = physics::simulate(&body, &member, pushed);
    let knots = member.knots.windows(2).filter(|w| w[1].t != w[0].t);
    replay
        .iter()
        .zip(knots)
        .map(|((state, _), w)| (state.angle - w[1].theta).abs())
        .fold(0.0, f64::max)
}

#[test]
fn the_loop_takes_a_pushed_block_back_where_the_open_loop_drifts_away() {
    let mut rng = common::rng();
    for s in scenarios(&mut rng) {
        let factor = slowed_factor(&s, 1.6);
        let start = phasedp::jobs::plan::live(&s, None, Some(factor)).unwrap();
        for fraction in [0.0, 0.5, 1.0] {
            let mut live = start.clone();
            live.set_beta(fraction).unwrap();
            live.advance(0.5 * live.plan().duration());
            live.push(PUSH).unwrap();
            while live.finished().is_none() {
                live.advance(0.01);
                assert_eq!(live.snapshot().mode, ContactMode::Rolling, "{s:?}");
            }
            let snap = live.snapshot();
            let finish = live.finished().unwrap();
            let drift = open_loop_drift(&s, live.plan(), fraction);
            println!(
                "{factor:.2} T*, β {fraction}, pushed {PUSH} rad/s halfway: closed loop {:.2e} rad off the plan, open loop {drift:.2e} rad; {}",
                snap.max_theta_error, finish.reason
            );
            assert!(finish.reached_goal, "{finish:?} on {s:?}");
            assert!(snap.max_theta_error < TRACKING_TOLERANCE_RAD, "{s:?}");
            assert!(drift > 10.0 * snap.max_theta_error, "{s:?}");
            assert!(snap.max_slip_speed < SLIP_DETECT);
        }
    }
}

#[test]
fn random_beta_keeps_random_blocks_rolling_on_the_plan() {
    let mut rng = common::rng();
    for (k, s) in scenarios(&mut rng).into_iter().enumerate() {
        // The time-optimal plan on the canonical block (on generated blocks the law can arrive
        // too fast there: a known limit, README "Executing a plan"), and plans with slack.
        let factors = match k {
            0 => vec![None, Some(slowed_factor(&s, 1.6))],
            _ => vec![Some(slowed_factor(&s, 1.6))],
        };
        for factor in factors {
            // On the time-optimal plan the law lags its clock by up to 5.3e-3 rad (measured).
            let tolerance = match factor {
                None => 1e-2,
                Some(_) => TRACKING_TOLERANCE_RAD,
            };
            let start = phasedp::jobs::plan::live(&s, None, factor).unwrap();
            for _ in 0..3 {
                let mut live = start.clone();
                while live.finished().is_none() {
                    live.set_beta(rng.random_range(0.0..=1.0)).unwrap();
                    live.advance(rng.random_range(1e-4..0.02));
                    assert_eq!(live.snapshot().mode, ContactMode::Rolling, "{s:?}");
                }
                let snap = live.snapshot();
                let finish = live.finished().unwrap();
                println!(
                    "{factor:?}: {:.2e} rad off the plan; {}",
                    snap.max_theta_error, finish.reason
                );
                assert!(finish.reached_goal, "{factor:?}: {finish:?} on {s:?}");
                assert!(snap.max_theta_error < tolerance, "{s:?}");
                assert!(snap.max_slip_speed < SLIP_DETECT);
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
