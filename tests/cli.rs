//! The built binary, run in a temporary directory: what it writes, and how it refuses bad input.

use std::path::Path;

mod common;
use common::{assert_bad_inputs, phasedp, snapshot};

fn read_npy<T: npyz::Deserialize>(path: &Path) -> (Vec<u64>, String, Vec<T>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype().descr().trim_matches('\'').to_string();
    assert_eq!(npy.order(), npyz::Order::C);
    (shape, dtype, npy.into_vec().unwrap())
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn check_cone_outputs(out: &Path, backend_kind: &str) {
    let s = summary(out);
    for key in [
        "command",
        "version",
        "scenario",
        "grid",
        "backend",
        "timings_s",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(s["command"], "cone");
    assert_eq!(s["backend"]["kind"], backend_kind);
    assert_eq!(s["scenario"]["contact"]["friction"], 1.5);
    assert_eq!(s["grid"]["theta"][2], 65);
    assert_eq!(s["grid"]["theta_dot"][2], 33);
    for phase in ["cone", "render", "total"] {
        assert!(s["timings_s"][phase].as_f64().unwrap() >= 0.0);
    }
    let fraction = s["feasible_fraction"].as_f64().unwrap();
    assert!(fraction > 0.5 && fraction < 1.0, "{fraction}");
    // At the exact start state (0, 0): the LP values.
    assert!((s["lower_at_start"].as_f64().unwrap() + 237.2476).abs() < 1e-3);
    assert!((s["upper_at_start"].as_f64().unwrap() - 61.22449).abs() < 1e-4);

    let (shape, dtype, lower) = read_npy::<f32>(&out.join("lower.npy"));
    assert_eq!((shape, dtype.as_str()), (vec![33, 65], "<f4"));
    let (_, _, upper) = read_npy::<f32>(&out.join("upper.npy"));
    let (shape, dtype, feasible) = read_npy::<u8>(&out.join("feasible.npy"));
    assert_eq!((shape, dtype.as_str()), (vec![33, 65], "|u1"));
    // The start (0, 0) is node (0, 16) of a 33-row grid over [-20, 20]: row 16 is θ̇ = 0.
    let k = 16 * 65;
    assert_eq!(s["start_node"]["index"], serde_json::json!([0, 16]));
    assert_eq!(feasible[k], 1);
    assert!((lower[k] + 237.2476).abs() < 1e-3 && (upper[k] - 61.22449).abs() < 1e-3);
    assert_eq!(s["start_node"]["lower"].as_f64().unwrap() as f32, lower[k]);
    // Row 0 is θ̇ = -20: infeasible everywhere (the feasible band is about |θ̇| < 18), NaN bounds.
    assert!(feasible[..65].iter().all(|&f| f == 0));
    assert!(lower[..65].iter().all(|x| x.is_nan()));
    let count = feasible.iter().filter(|&&f| f == 1).count() as f64 / feasible.len() as f64;
    assert!((count - fraction).abs() < 1e-12);

    let png = image::open(out.join("cone.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (1200, 820));
    let non_white = png.pixels().filter(|p| p.0 != [255, 255, 255]).count() as f64;
    assert!(
        non_white / (1200.0 * 820.0) > 0.5,
        "cone.png is mostly blank"
    );
    let colours: std::collections::HashSet<[u8; 3]> = png.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() > 100,
        "cone.png has only {} colours",
        colours.len()
    );
}

#[test]
fn cone_writes_every_file_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &["cone", "--grid", "65x33", "--backend", "cpu", "--quiet"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        o.stderr.is_empty(),
        "--quiet printed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    check_cone_outputs(&dir.path().join("out"), "cpu");
}

#[test]
fn cone_writes_every_file_gpu() {
    if common::gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &["cone", "--grid", "65x33", "--backend", "gpu", "--out", "g"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_cone_outputs(&dir.path().join("g"), "gpu");
}

#[test]
fn config_file_and_set_are_applied() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("s.toml"),
        "[contact]\nfriction = 1.3\n[grid]\nsize = [40, 30]\n",
    )
    .unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "cone",
            "--config",
            "s.toml",
            "--set",
            "palm.max_accel=[12, 4]",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.path().join("out"));
    assert_eq!(s["scenario"]["contact"]["friction"], 1.3);
    assert_eq!(
        s["scenario"]["palm"]["max_accel"],
        serde_json::json!([12.0, 4.0])
    );
    assert_eq!(s["grid"]["theta"][2], 40);
}

#[test]
fn bad_input_exits_2_names_the_key_and_keeps_earlier_output() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &["cone", "--grid", "33x17", "--backend", "cpu", "--quiet"],
    );
    assert!(o.status.success());
    let out = dir.path().join("out");
    let before = snapshot(&out);
    std::fs::write(dir.path().join("typo.toml"), "[contact]\nfrction = 1.3\n").unwrap();
    std::fs::write(dir.path().join("broken.toml"), "[contact\nfriction = 1.3\n").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "block.length=-0.1"], "block.length"),
        (&["--set", "block.width=0"], "block.width"),
        (&["--set", "block.mass=nan"], "block.mass"),
        (&["--set", "contact.friction=-1"], "contact.friction"),
        (&["--set", "palm.max_accel=[15, 0]"], "palm.max_accel"),
        (&["--set", "world.gravity=inf"], "world.gravity"),
        (&["--set", "grid.theta=[1.0, 0.5]"], "grid.theta"),
        (&["--set", "grid.theta_dot=[5, 5]"], "grid.theta_dot"),
        (&["--set", "grid.size=[1, 100]"], "grid.size"),
        (&["--grid", "64x1"], "grid.size"),
        (&["--grid", "64by64"], "--grid"),
        (&["--set", "goal.theta_min=3.0"], "goal.theta_min"),
        (&["--set", "goal.theta_dot=[1, 0]"], "goal.theta_dot"),
        (&["--set", "goal.theta_dot=[0, 25]"], "goal.theta_dot"),
        (&["--set", "start.state=[-1, 0]"], "start.state"),
        (&["--set", "margin.speed=-0.5"], "margin.speed"),
        (&["--set", "margin.speed=20"], "margin.speed"),
        (&["--set", "contact.fricton=1.3"], "contact.fricton"),
        (&["--set", "contact.friction"], "--set"),
        (&["--set", "contact.friction=fast"], "contact.friction"),
        (&["--set", "grid.size=[10.5, 10]"], "grid.size"),
        (&["--config", "typo.toml"], "contact.frction"),
        (&["--config", "broken.toml"], "broken.toml"),
        (&["--config", "missing.toml"], "missing.toml"),
        (&["--grid", "200000x200000"], "200000x200000"),
        (&["--backend", "quantum"], "quantum"),
    ];
    for (args, key) in cases {
        let mut all = vec!["cone", "--quiet"];
        if !args.contains(&"--backend") {
            all.extend(["--backend", "cpu"]);
        }
        all.extend_from_slice(args);
        let o = phasedp(dir.path(), &all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(key),
            "{args:?}: message does not name {key}: {stderr}"
        );
        assert!(
            stderr.lines().filter(|l| !l.trim().is_empty()).count() <= 3,
            "{args:?}: not one clear sentence: {stderr}"
        );
        assert_eq!(
            snapshot(&out),
            before,
            "{args:?} changed the earlier output"
        );
    }
}

#[test]
fn solve_writes_every_file_and_is_the_default_command() {
    let dir = tempfile::tempdir().unwrap();
    // No command: solve.
    let o = phasedp(
        dir.path(),
        &["--grid", "129x129", "--backend", "cpu", "--quiet"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let s = summary(&out);
    assert_eq!(s["command"], "solve");
    let v = s["start_cost_s"].as_f64().unwrap();
    assert!((v / 0.241947 - 1.0).abs() < 0.01, "{v}");
    assert_eq!(s["solve"]["method"], "march");
    assert!(s["solve"]["passes"].as_u64().unwrap() >= 1);
    assert_eq!(s["solve"]["converged"], true);
    assert!(s["solve"]["residual_s"].as_f64().unwrap() <= 1e-7);
    assert_eq!(s["rollout"]["reached_goal"], true);
    let d = s["rollout"]["duration_s"].as_f64().unwrap();
    assert!((d / v - 1.0).abs() < 0.01, "rollout {d} vs V {v}");

    let (shape, dtype, cost) = read_npy::<f32>(&out.join("cost_to_go.npy"));
    assert_eq!((shape, dtype.as_str()), (vec![129, 129], "<f4"));
    let (shape, _, policy) = read_npy::<f32>(&out.join("policy.npy"));
    assert_eq!(shape, vec![129, 129]);
    // Row 0 (θ̇ = −20) is infeasible: unreachable (+inf) and no control (NaN).
    assert!(cost[..129].iter().all(|c| *c == f32::INFINITY));
    assert!(policy[..129].iter().all(|p| p.is_nan()));
    // The start (0, 0) is node (0, 64): its stored value is close to V(start).
    assert!((cost[64 * 129] as f64 / v - 1.0).abs() < 0.02);
    // Goal nodes cost nothing.
    assert_eq!(cost[64 * 129 + 128], 0.0);

    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,theta,theta_dot,theta_ddot"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 100);
    assert!(rows.windows(2).all(|w| w[1][0] >= w[0][0]));
    assert_eq!(rows[0][..3], [0.0, 0.0, 0.0]);
    assert!((rows.last().unwrap()[0] - d).abs() < 1e-9);

    let png = image::open(out.join("cost_to_go.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (1200, 820));
    let colours: std::collections::HashSet<[u8; 3]> = png.pixels().map(|p| p.0).collect();
    assert!(colours.len() > 100);
}

#[test]
fn solve_value_iteration_and_gpu_run() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "solve",
            "--method",
            "value-iteration",
            "--grid",
            "65x65",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.path().join("out"));
    assert_eq!(s["solve"]["method"], "value-iteration");
    assert!(s["solve"]["dt_s"].as_f64().unwrap() > 0.0);
    if common::gpu().is_some() {
        let o = phasedp(
            dir.path(),
            &[
                "solve",
                "--grid",
                "33x33",
                "--backend",
                "gpu",
                "--quiet",
                "--out",
                "g",
            ],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(summary(&dir.path().join("g"))["backend"]["kind"], "gpu");
    }
}

#[test]
fn unreachable_goal_is_a_result() {
    // μ below l/w: the block cannot be tipped from rest.
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "solve",
            "--set",
            "contact.friction=1.0",
            "--grid",
            "65x65",
            "--backend",
            "cpu",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot be reached"));
    let out = dir.path().join("out");
    let s = summary(&out);
    assert!(s["start_cost_s"].is_null());
    assert_eq!(s["rollout"]["reached_goal"], false);
    assert!(out.join("cost_to_go.png").exists() && out.join("cost_to_go.npy").exists());
}

#[test]
fn solve_bad_input_exits_2_and_keeps_earlier_output() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &["solve", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    assert!(o.status.success());
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "dp.controls=1"], "dp.controls"),
        (&["--set", "start.state=[0, 30]"], "start.state"),
        (&["--set", "start.state=[0, 19]"], "start.state"),
        (&["--set", "goal.theta_dot=[0.3, 0.35]"], "goal"),
        (&["--dt=-1"], "--dt"),
        (&["--tolerance", "0"], "--tolerance"),
        (&["--max-passes", "0"], "--max-passes"),
        (&["--method", "magic"], "magic"),
    ];
    assert_bad_inputs(
        dir.path(),
        &["solve", "--grid", "33x33", "--backend", "cpu", "--quiet"],
        cases,
        Some(&dir.path().join("out")),
    );
}

#[test]
fn reach_writes_every_file_and_reports_an_empty_funnel() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "reach",
            "--grid",
            "129x129",
            "--backend",
            "cpu",
            "--quiet",
            "--budget-factor",
            "1.5",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let s = summary(&out);
    assert_eq!(s["command"], "reach");
    let t = s["start_cost_s"].as_f64().unwrap();
    assert!((t / 0.241947 - 1.0).abs() < 0.01);
    assert!((s["budget_s"].as_f64().unwrap() - 1.5 * t).abs() < 1e-9);
    assert_eq!(s["funnel_empty"], false);
    let funnel_fraction = s["areas"]["funnel"]["fraction_of_feasible"]
        .as_f64()
        .unwrap();
    let both = s["areas"]["both"]["fraction_of_feasible"].as_f64().unwrap();
    assert!(
        funnel_fraction > 0.05 && funnel_fraction <= both,
        "{funnel_fraction} {both}"
    );
    let (shape, dtype, funnel) = read_npy::<u8>(&out.join("funnel.npy"));
    assert_eq!((shape, dtype.as_str()), (vec![129, 129], "|u1"));
    let (_, _, come) = read_npy::<f32>(&out.join("time_to_come.npy"));
    let (_, _, go) = read_npy::<f32>(&out.join("time_to_go.npy"));
    let budget = s["budget_s"].as_f64().unwrap();
    for k in 0..funnel.len() {
        assert_eq!(
            funnel[k] == 1,
            come[k] as f64 + go[k] as f64 <= budget,
            "node {k}"
        );
    }
    assert_eq!(
        funnel.iter().filter(|&&f| f == 1).count(),
        s["areas"]["funnel"]["nodes"].as_u64().unwrap() as usize
    );
    let png = image::open(out.join("reach.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (1200, 820));

    // A budget below the optimum: an empty funnel, reported, not an error.
    let o = phasedp(
        dir.path(),
        &[
            "reach",
            "--grid",
            "65x65",
            "--backend",
            "cpu",
            "--budget",
            "0.1",
            "--out",
            "tight",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("funnel is empty"));
    let s = summary(&dir.path().join("tight"));
    assert_eq!(s["funnel_empty"], true);
    assert_eq!(s["areas"]["funnel"]["nodes"], 0);
}

#[test]
fn reach_bad_input_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--budget=-1"], "--budget"),
        (&["--budget-factor", "0"], "--budget-factor"),
        (&["--budget", "1", "--budget-factor", "2"], "--budget"),
        (&["--set", "start.state=[0.5, 0]"], "start.state"),
    ];
    assert_bad_inputs(
        dir.path(),
        &["reach", "--grid", "33x33", "--backend", "cpu", "--quiet"],
        cases,
        None,
    );
}

/// A second run into an output directory keeps the directory's mode (and owner and group): a
/// private 700 stays private, a shared 2775 keeps its setgid bit, where the swap of a staged
/// directory used to reset both to 755.
#[test]
fn a_second_run_keeps_the_output_directorys_mode() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    for mode in [0o700, 0o2775, 0o750] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        std::fs::create_dir(&out).unwrap();
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(mode)).unwrap();
        let before = std::fs::metadata(&out).unwrap();
        for _ in 0..2 {
            let o = phasedp(
                dir.path(),
                &["cone", "--grid", "33x33", "--backend", "cpu", "--quiet"],
            );
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
        let after = std::fs::metadata(&out).unwrap();
        assert_eq!(after.mode() & 0o7777, before.mode() & 0o7777, "{mode:o}");
        assert_eq!((after.uid(), after.gid()), (before.uid(), before.gid()));
        assert!(out.join("summary.json").is_file());
    }
}

/// Inputs are read through a bounded reader: a device or a FIFO is refused at once with a
/// sentence (it used to read /dev/zero without end, and block on a FIFO with Ctrl-C ignored).
#[test]
fn devices_and_fifos_are_refused_as_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid C string.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let fifo = fifo.to_str().unwrap();
    for (args, word) in [
        (vec!["plan", "--schedule", "/dev/zero"], "a device"),
        (vec!["plan", "--schedule", fifo], "a FIFO"),
        (vec!["cone", "--config", fifo], "a FIFO"),
        (vec!["cone", "--config", "/dev/zero"], "a device"),
    ] {
        let o = phasedp(dir.path(), &args);
        let said = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {said}");
        assert!(
            said.contains(word) && said.contains(args[1]),
            "{args:?}: {said}"
        );
    }
}

/// `--steps` is a problem's plan's: `plan`, `animate` and `execute` on the block refuse it with
/// a sentence (execute used to take it and ignore it).
#[test]
fn steps_is_refused_where_the_block_is_planned() {
    let dir = tempfile::tempdir().unwrap();
    for command in ["plan", "animate", "execute"] {
        let o = phasedp(dir.path(), &[command, "--steps", "10", "--quiet"]);
        let said = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{command}: {said}");
        assert!(
            said.contains("--steps") && said.contains("--problem"),
            "{command}: {said}"
        );
        assert!(!dir.path().join("out").exists(), "{command} wrote output");
    }
}
