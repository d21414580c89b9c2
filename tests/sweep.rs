//! `phasedp sweep`: points equal single solves, the feasibility-from-rest boundary matches the
//! closed form, shards merge into the whole, bad input is refused.

use std::path::Path;

mod common;
use common::phasedp;

/// The rows of a sweep.csv as maps column -> text.
fn rows(path: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn run_ok(dir: &Path, args: &[&str]) {
    let o = phasedp(dir, args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_sweep_point_equals_a_single_solve() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            "contact.friction=1.4:1.6:3",
            "--grid",
            "65x65",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "sw",
        ],
    );
    run_ok(
        d,
        &[
            "solve",
            "--set",
            "contact.friction=1.5",
            "--grid",
            "65x65",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "one",
        ],
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("one/summary.json")).unwrap())
            .unwrap();
    let single = s["start_cost_s"].as_f64().unwrap();
    let r = rows(&d.join("sw/sweep.csv"));
    assert_eq!(r.len(), 3);
    assert_eq!(r[1]["contact.friction"], "1.5");
    assert_eq!(
        r[1]["start_cost_s"].parse::<f64>().unwrap(),
        single,
        "sweep point differs from solve"
    );
    // Away from the boundary the DP and the exact bang-bang optimum agree to the grid's error.
    for row in &r {
        let (v, b): (f64, f64) = (
            row["start_cost_s"].parse().unwrap(),
            row["bang_bang_s"].parse().unwrap(),
        );
        assert!((v / b - 1.0).abs() < 0.03, "{row:?}");
    }
}

/// With a2 < g, tipping from rest needs exactly μ > l/w and a1 > (l/w)(g − a2) (docs/model.md, section 4): the
/// sweeps' verdicts must switch there (points within 0.02 of a threshold are not judged).
#[test]
fn feasibility_from_rest_matches_the_closed_form() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (l, w, g, a2) = (0.10, 0.08, 9.81, 5.0);
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            "contact.friction=1.0:1.5:11",
            "--grid",
            "129x129",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "mu",
        ],
    );
    for row in rows(&d.join("mu/sweep.csv")) {
        let mu: f64 = row["contact.friction"].parse().unwrap();
        if (mu - l / w).abs() > 0.02 {
            assert_eq!(row["feasible_from_rest"] == "1", mu > l / w, "μ = {mu}");
        }
    }
    let threshold = l / w * (g - a2);
    run_ok(
        d,
        &[
            "sweep",
            "--vary",
            "palm.max_accel.0=4:8:9",
            "--grid",
            "129x129",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            "a1",
        ],
    );
    let a1_rows = rows(&d.join("a1/sweep.csv"));
    assert_eq!(a1_rows.len(), 9);
    for row in a1_rows {
        let a1: f64 = row["palm.max_accel.0"].parse().unwrap();
        if (a1 - threshold).abs() > 0.02 {
            assert_eq!(
                row["feasible_from_rest"] == "1",
                a1 > threshold,
                "a1 = {a1}, threshold {threshold}"
            );
        }
    }
}

#[test]
fn shards_merge_into_the_whole_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vary = [
        "--vary",
        "contact.friction=1.3:1.7:3",
        "--vary",
        "palm.max_accel.0=12:18:2",
    ];
    let common = ["--grid", "49x49", "--backend", "cpu", "--quiet"];
    let run = |extra: &[&str]| {
        let mut args = vec!["sweep"];
        args.extend_from_slice(&vary);
        args.extend_from_slice(&common);
        args.extend_from_slice(extra);
        run_ok(d, &args);
    };
    run(&["--out", "whole"]);
    run(&["--shard", "0/2", "--out", "s0"]);
    run(&["--shard", "1/2", "--out", "s1"]);
    run_ok(
        d,
        &["sweep", "--merge", "s0", "s1", "--out", "merged", "--quiet"],
    );
    let strip = |mut r: Vec<std::collections::BTreeMap<String, String>>| {
        for row in &mut r {
            row.remove("wall_s");
        }
        r
    };
    let (whole, merged) = (
        strip(rows(&d.join("whole/sweep.csv"))),
        strip(rows(&d.join("merged/sweep.csv"))),
    );
    assert_eq!(whole.len(), 6);
    assert_eq!(whole, merged);
    assert_eq!(rows(&d.join("s0/sweep.csv")).len(), 3);
    assert!(d.join("merged/sweep.png").exists());
}

#[test]
fn sweep_bad_input_exits_2_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: &[(&[&str], &str)] = &[
        (&["--vary", "contact.friction"], "--vary"),
        (&["--vary", "contact.friction=1.2:2.0"], "--vary"),
        (&["--vary", "contact.friction=1.2:2.0:0"], "--vary"),
        (&["--vary", "contact.friction=a:2.0:3"], "--vary"),
        (&["--vary", "contact.frction=1.2:2.0:3"], "contact.frction"),
        (&["--vary", "palm.max_accel.2=1:2:3"], "palm.max_accel.2"),
        (&["--vary", "contact.friction=-1:2:3"], "contact.friction"),
        (
            &["--vary", "contact.friction=1.2:2:3", "--shard", "2/2"],
            "--shard",
        ),
        (
            &["--vary", "contact.friction=1.2:2:3", "--shard", "1/0"],
            "--shard",
        ),
        (
            &["--vary", "contact.friction=1.2:2:3", "--shard", "x"],
            "--shard",
        ),
        (&["--merge", "nowhere"], "nowhere"),
        (&[], "--vary"),
    ];
    for (args, key) in cases {
        let mut all = vec!["sweep", "--grid", "33x33", "--backend", "cpu", "--quiet"];
        all.extend_from_slice(args);
        let o = phasedp(d, &all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(key), "{args:?}: {stderr}");
        assert!(!d.join("out").exists(), "{args:?} wrote output");
    }
}
