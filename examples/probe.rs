use phasedp::{backend::Backend, dp::*, grid::Grid, model::TippingModel, scenario::Scenario};
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(257);
    let mut s = Scenario::default();
    s.grid.size = [n, n];
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let t = std::time::Instant::now();
    let field = Backend::Cpu.cone_field(&model, &grid).unwrap();
    let t_cone = t.elapsed();
    let problem = Problem::tipping(&s, &model, &field).unwrap();
    let t = std::time::Instant::now();
    let out = phasedp::cpu::march::march(&problem.march_inputs(), 2, 20, 1e-7);
    let t_march = t.elapsed();
    let sol = Solution {
        method: Method::March,
        value: out.value,
        policy: out.policy,
        rims: out.rims,
        passes: out.passes,
        residual: out.residual,
        converged: true,
    };
    let c = phasedp::rollout::march_choice(&problem, &sol, 0.0, 0.0).unwrap();
    let r = phasedp::rollout::rollout([0.0, 0.0], 100000, |a, b| {
        phasedp::rollout::march_choice(&problem, &sol, a, b)
    });
    let last = r.samples[r.samples.len() - 1];
    println!("last {:?} n_samples {}", last, r.samples.len());
    println!(
        "choice there: {:?}",
        phasedp::rollout::march_choice(&problem, &sol, last.theta as f32, last.theta_dot as f32)
    );
    let tstar = 0.241947;
    println!("n={n} V(0,0)={:.6} err={:+.4}% rollout={:.6} reached={} passes={} residual={} cone {:?} march {:?}", c.cost, (c.cost as f64/tstar-1.0)*100.0, r.duration(), r.reached_goal, sol.passes, sol.residual, t_cone, t_march);
}
#[allow(dead_code)]
fn dbg() {}
