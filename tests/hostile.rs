//! The program tried as a hostile user would: each class of bad input gets exit 2 with one
//! sentence naming the value, no panic, no hang, and the earlier output intact; interruption and
//! killed runs leave no mix of files.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{assert_bad_inputs, phasedp, run_ok, snapshot, summary_json as summary};

#[test]
fn counts_and_sizes_are_checked_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        d,
        &["cone", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    let out = d.join("out");
    let big = "contact.friction=1.2:2.0:10000000000";
    let cases: &[(&[&str], &str)] = &[
        (&["sweep", "--vary", big], "10000000000"),
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1.2:2.0:4294967296",
                "--vary",
                "palm.max_accel.0=10:20:4294967296",
            ],
            "4294967296",
        ),
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1.2:2.0:1000",
                "--vary",
                "palm.max_accel.0=10:20:1001",
            ],
            "at most 1000000 points",
        ),
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1.2:2:18446744073709551615",
            ],
            "18446744073709551615",
        ),
        (
            &["sweep", "--vary", "contact.friction=1.2:2.0:100000000"],
            "100000000",
        ),
        (&["solve", "--set", "dp.controls=1000000000"], "dp.controls"),
        (&["plan", "--duration", "1e9"], "--duration"),
        (&["solve", "--max-passes", "4294967295"], "--max-passes"),
    ];
    let t = Instant::now();
    let huge: &[(&[&str], &str)] = &[
        (
            &["solve", "--set", "grid.size=[4294967296, 2]"],
            "grid.size",
        ),
        (&["solve", "--grid", "1048576x1048576"], "1048576x1048576"),
    ];
    assert_bad_inputs(d, &["--backend", "cpu", "--quiet"], huge, Some(&out));
    assert_bad_inputs(
        d,
        &["--grid", "33x33", "--backend", "cpu", "--quiet"],
        cases,
        Some(&out),
    );
    assert!(
        t.elapsed() < Duration::from_secs(60),
        "refusals must come at once"
    );
}

#[test]
fn empty_shards_and_bad_merges_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = ["--grid", "33x33", "--backend", "cpu", "--quiet"];
    let sweep = |vary: &[&str], extra: &[&str]| {
        let mut args = vec!["sweep"];
        for v in vary {
            args.extend(["--vary", v]);
        }
        args.extend_from_slice(&base);
        args.extend_from_slice(extra);
        args.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let one = ["contact.friction=1.3:1.6:4"];
    let two = ["contact.friction=1.3:1.6:2", "palm.max_accel.0=12:18:2"];
    let go = |args: Vec<String>| {
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        run_ok(d, &refs);
    };
    go(sweep(&one, &["--shard", "0/2", "--out", "a0"]));
    go(sweep(&one, &["--shard", "1/2", "--out", "a1"]));
    go(sweep(
        &["contact.friction=1.3:1.7:4"],
        &["--shard", "1/2", "--out", "other-range"],
    ));
    let mut fine = sweep(&one, &["--shard", "1/2", "--out", "other-grid"]);
    let at = fine.iter().position(|a| a == "33x33").unwrap();
    fine[at] = "41x41".into();
    go(fine);
    go(sweep(&two, &["--out", "two"]));
    // A header-only table (a shard whose points were lost).
    std::fs::create_dir(d.join("empty")).unwrap();
    std::fs::copy(d.join("a1/summary.json"), d.join("empty/summary.json")).unwrap();
    let text = std::fs::read_to_string(d.join("a1/sweep.csv")).unwrap();
    std::fs::write(d.join("empty/sweep.csv"), text.lines().next().unwrap()).unwrap();

    run_ok(
        d,
        &["cone", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    let cases: &[(&[&str], &str)] = &[
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1.3:1.6:4",
                "--shard",
                "7/10",
            ],
            "7/10",
        ),
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1.3:1.6:2",
                "--vary",
                "palm.max_accel.0=12:18:2",
                "--shard",
                "7/10",
            ],
            "7/10",
        ),
        (&["sweep", "--merge", "a0", "empty"], "no points"),
        (&["sweep", "--merge", "empty"], "no points"),
        (&["sweep", "--merge", "a0", "other-range"], "vary differs"),
        (&["sweep", "--merge", "a0", "other-grid"], "differs"),
        (&["sweep", "--merge", "a0"], "shard 1/2 is missing"),
        (&["sweep", "--merge", "a0", "a0"], "a0"),
        (&["sweep", "--merge", "a0", "two"], "differs"),
        (
            &[
                "sweep",
                "--vary",
                "contact.friction=1:2:3",
                "--vary",
                "contact.friction=1:2:3",
            ],
            "swept twice",
        ),
        (
            &[
                "sweep",
                "--vary",
                "palm.max_accel=[1,2]:2:3",
                "--vary",
                "palm.max_accel.0=1:2:3",
            ],
            "--vary",
        ),
        (&["sweep", "--vary", "dp.controls=2:10.5:3"], "dp.controls"),
    ];
    assert_bad_inputs(d, &base, cases, Some(&d.join("out")));
    // The good merge still works, and its summary is the shards' grid, not --grid's.
    run_ok(
        d,
        &[
            "sweep", "--merge", "a0", "a1", "--quiet", "--out", "m", "--grid", "99x99",
        ],
    );
    assert_eq!(summary(&d.join("m"))["grid"]["theta"][2], 33);
    assert_eq!(summary(&d.join("m"))["points"], 4);
}

#[test]
fn controls_can_be_swept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            "dp.controls=2:10:3",
            "--grid",
            "33x33",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let text = std::fs::read_to_string(d.join("out/sweep.csv")).unwrap();
    let controls: Vec<&str> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap())
        .collect();
    assert_eq!(controls, ["2", "6", "10"]);
}

#[test]
fn wrong_results_are_now_refused_or_right() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let base = ["--grid", "129x129", "--backend", "cpu", "--quiet"];
    // A budget below the optimum: an empty funnel, at once.
    let t = Instant::now();
    run_ok(
        d,
        &[
            "reach", "--budget", "1e-6", "--out", "tiny", base[0], base[1], base[2], base[3],
            base[4],
        ],
    );
    assert!(t.elapsed() < Duration::from_secs(30));
    let s = summary(&d.join("tiny"));
    assert_eq!(s["funnel_empty"], true, "{s}");
    run_ok(
        d,
        &[
            "reach",
            "--budget-factor",
            "0.99",
            "--out",
            "r",
            base[0],
            base[1],
            base[2],
            base[3],
            base[4],
        ],
    );
    assert_eq!(summary(&d.join("r"))["funnel_empty"], true);
    run_ok(
        d,
        &[
            "reach",
            "--budget-factor",
            "1.01",
            "--out",
            "r2",
            base[0],
            base[1],
            base[2],
            base[3],
            base[4],
        ],
    );
    assert_eq!(summary(&d.join("r2"))["funnel_empty"], false);

    // Value iteration with a step the grid cannot carry is refused; one it can gives V(start).
    run_ok(
        d,
        &[
            "cone", "--out", "keep", base[0], base[1], base[2], base[3], base[4],
        ],
    );
    let cases: &[(&[&str], &str)] = &[
        (
            &["solve", "--method", "value-iteration", "--dt", "0.001"],
            "--dt",
        ),
        (
            &["solve", "--method", "value-iteration", "--dt", "1e-9"],
            "--dt",
        ),
        (
            &["solve", "--dt", "0.01"],
            "applies only to value iteration (method value-iteration",
        ),
        (&["solve", "--out", "keep/summary.json"], "is a file"),
        (&["animate", "--slowdown", "1001"], "--slowdown"),
    ];
    assert_bad_inputs(d, &base, cases, Some(&d.join("keep")));
    run_ok(
        d,
        &[
            "solve",
            "--method",
            "value-iteration",
            "--dt",
            "0.02",
            "--out",
            "vi",
            base[0],
            base[1],
            base[2],
            base[3],
            base[4],
        ],
    );
    let v = summary(&d.join("vi"))["start_cost_s"].as_f64().unwrap();
    let exact = phasedp::model::tipping::bang_bang::optimum(
        &phasedp::model::tipping::scenario::Scenario::default(),
    )
    .unwrap()
    .time;
    assert!(v > exact && v < 1.1 * exact, "{v} vs {exact}");

    // A slow-motion GIF that hits the frame cap says the frame rate it plays at.
    run_ok(
        d,
        &[
            "animate",
            "--slowdown",
            "1000",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "gif",
        ],
    );
    let a = &summary(&d.join("gif"))["animation"];
    assert_eq!(a["frames_capped"], true, "{a}");
    assert!(
        a["fps"].as_f64().unwrap() < 20.0 && a["fps_asked"] == 20,
        "{a}"
    );

    // Just above T*, every member keeps contact (the fractions sit inside β's interval).
    run_ok(
        d,
        &[
            "plan",
            "--duration",
            "0.24195",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "near",
        ],
    );
    assert_eq!(summary(&d.join("near"))["physics_check"]["passed"], true);
}

#[test]
fn small_inputs_get_one_sentence_each() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        d,
        &["cone", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    std::fs::write(d.join("bad.toml"), "[contact]\nfriction = = 1\n").unwrap();
    std::fs::write(d.join("huge.toml"), vec![b' '; 2 << 20]).unwrap();
    let long = format!("contact.friction={}", "x".repeat(100_000));
    let cases: &[(&[&str], &str)] = &[
        (&["--set", "dp.controls=-1"], "from 2 to 1000"),
        (&["--set", "dp.controls=0"], "from 2 to 1000"),
        (&["--set", "dp.controls=1"], "from 2 to 1000"),
        (&["--set", "contact.friction=1e400"], "contact.friction"),
        (
            &["--set", "contact.friction=NaN"],
            "must be positive and finite",
        ),
        (
            &["--set", "contact.friction=nan"],
            "must be positive and finite",
        ),
        (&["--config", "bad.toml"], "line 2, column"),
        (&["--config", "huge.toml"], "at most 1048576 bytes"),
        (&["--config", "/dev/zero"], "at most 1048576 bytes"),
        (&["--set", &long], "characters)"),
        (&["solve", "--method", "newton"], "newton"),
    ];
    let o = phasedp(d, &["--backend", "tpu", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`auto`, `gpu` or `cpu`"));
    assert_bad_inputs(
        d,
        &["--grid", "33x33", "--backend", "cpu", "--quiet"],
        cases,
        Some(&d.join("out")),
    );
    // The long value is quoted, not echoed whole.
    let o = phasedp(d, &["--set", &long, "--quiet"]);
    assert!(o.stderr.len() < 1000, "{} bytes of error", o.stderr.len());
    // One key syntax everywhere: --set takes the element keys --vary takes.
    run_ok(
        d,
        &[
            "--set",
            "palm.max_accel.0=12",
            "--grid",
            "33x33",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "el",
        ],
    );
    assert_eq!(
        summary(&d.join("el"))["scenario"]["palm"]["max_accel"][0],
        12.0
    );
}

/// The files of `dir` with their bytes, leaving out nothing (hidden files too).
fn everything(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

#[test]
fn an_interrupted_run_leaves_the_earlier_output_and_a_killed_one_is_cleaned_up() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let slow = [
        "solve",
        "--method",
        "value-iteration",
        "--grid",
        "1025x1025",
        "--backend",
        "cpu",
        "--quiet",
    ];
    run_ok(
        d,
        &["solve", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    let before = snapshot(&d.join("out"));
    for signal in ["INT", "TERM", "KILL"] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_phasedp"))
            .current_dir(d)
            .args(slow)
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(1500));
        let _ = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status();
        let status = child.wait().unwrap();
        if signal != "KILL" {
            assert_eq!(
                status.code(),
                Some(130),
                "SIGINT/SIGTERM: cancelled, exit 130"
            );
        }
        assert_eq!(
            snapshot(&d.join("out")),
            before,
            "SIG{signal} changed the output"
        );
    }
    // Whatever a killed run staged is removed by the next run that writes there.
    std::fs::create_dir(d.join(".out.phasedp-staging-999999999-0")).unwrap();
    std::fs::write(d.join("out/.summary.json.partial-999999999"), "x").unwrap();
    run_ok(
        d,
        &["cone", "--grid", "33x33", "--backend", "cpu", "--quiet"],
    );
    assert!(!d.join(".out.phasedp-staging-999999999-0").exists());
    assert!(!d.join("out/.summary.json.partial-999999999").exists());
    let names = everything(&d.join("out"));
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    // Files of another command in the same directory are kept by the swap.
    assert!(
        names.contains(&"cost_to_go.npy".to_string()) && names.contains(&"lower.npy".to_string())
    );
    let leftovers: Vec<String> = everything(d)
        .into_iter()
        .filter(|n| n.contains("staging"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn the_readme_cluster_recipe_runs_under_gnu_parallel() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let have = Command::new("parallel").arg("--version").output();
    if have.is_err() {
        assert!(
            std::env::var("CI").is_err(),
            "GNU parallel is not installed (CI installs it)"
        );
        println!("notice: GNU parallel not found; test skipped");
        return;
    }
    let bin = env!("CARGO_BIN_EXE_phasedp");
    let vary = "contact.friction=1.2:2.0:9";
    let o = Command::new("parallel")
        .current_dir(d)
        .args([
            "--will-cite",
            &format!("{bin} sweep --vary {vary} --grid 33x33 --backend cpu --quiet --shard {{}}/4 --out shard-{{}}"),
            ":::",
            "0",
            "1",
            "2",
            "3",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    run_ok(
        d,
        &[
            "sweep", "--merge", "shard-0", "shard-1", "shard-2", "shard-3", "--quiet", "--out",
            "merged",
        ],
    );
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            vary,
            "--grid",
            "33x33",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "whole",
        ],
    );
    let table = |dir: &str| {
        let text = std::fs::read_to_string(d.join(dir).join("sweep.csv")).unwrap();
        let (keys, mut points) = phasedp::jobs::sweep::table::read_csv(&text, dir).unwrap();
        for p in &mut points {
            p.wall_s = 0.0;
        }
        (keys, points)
    };
    assert_eq!(table("merged"), table("whole"));
    assert_eq!(table("whole").1.len(), 9);
    // Shards that do not belong together are refused.
    let o = phasedp(
        d,
        &[
            "sweep", "--merge", "shard-0", "shard-1", "shard-2", "--quiet", "--out", "bad",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard 3/4 is missing"));
}

#[test]
fn a_start_the_block_cannot_leave_is_a_result_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = phasedp::model::tipping::scenario::Scenario::default();
    let ratio = s.block.length / s.block.width;
    let [_, a2] = s.palm.max_accel;
    // Both thresholds of docs/model.md section 4 at equality: μ = l/w, a1 = (l/w)(g − a2).
    let mu = format!("contact.friction={ratio}");
    let a1 = format!("palm.max_accel=[{}, {a2}]", ratio * (s.world.gravity - a2));
    for (set, names) in [(&mu, "μ > l/w"), (&a1, "a1 > (l/w)(g − a2)")] {
        for cmd in ["plan", "animate"] {
            run_ok(
                d,
                &[
                    cmd,
                    "--set",
                    set,
                    "--backend",
                    "cpu",
                    "--quiet",
                    "--out",
                    cmd,
                ],
            );
            let summary = summary(&d.join(cmd));
            assert_eq!(summary["duration_s"], serde_json::Value::Null, "{set}");
            let reason = summary["no_plan_reason"].as_str().unwrap();
            assert!(reason.contains(names), "{set}: {reason}");
        }
        // Every command says why, in the same words.
        for cmd in ["plan", "solve", "reach", "cone"] {
            run_ok(
                d,
                &[
                    cmd,
                    "--set",
                    set,
                    "--grid",
                    "65x65",
                    "--backend",
                    "cpu",
                    "--quiet",
                    "--out",
                    cmd,
                ],
            );
            let summary = summary(&d.join(cmd));
            let reason = summary["unreachable_reason"].as_str().unwrap_or("");
            assert!(reason.contains(names), "{cmd} {set}: {reason}");
            if cmd == "reach" {
                assert!(summary["budget_s"].is_null(), "{set}");
                assert!(summary["t_star_s"].is_null(), "{set}");
                assert!(summary["start_cost_s"].is_null(), "{set}");
            }
        }
        let o = phasedp(d, &["plan", "--set", set, "--duration", "1", "--quiet"]);
        assert_eq!(o.status.code(), Some(2));
    }
    // The sweep marks the point not feasible from rest, with no artefact values.
    let vary = format!("contact.friction={}:{}:3", ratio - 0.05, ratio + 0.05);
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            &vary,
            "--grid",
            "65x65",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let text = std::fs::read_to_string(d.join("out/sweep.csv")).unwrap();
    let middle: Vec<&str> = text.lines().nth(2).unwrap().split(',').collect();
    assert_eq!(&middle[2..5], ["0", "", ""], "{text}");
}

#[test]
fn a_quiet_gpu_run_prints_nothing() {
    // The software Vulkan driver complains about XDG_RUNTIME_DIR on every probe when it is unset;
    // the binary points it at a private directory first, so --quiet is quiet.
    if common::gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_phasedp"))
        .current_dir(dir.path())
        .env_remove("XDG_RUNTIME_DIR")
        .args(["cone", "--grid", "33x33", "--backend", "gpu", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert_eq!(String::from_utf8_lossy(&o.stderr), "");
}
