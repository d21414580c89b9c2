//! `--problem FILE.npz` from the command line: what `cone` and `solve` write for a problem of
//! rows, and how bad problem files are refused (exit 2, one sentence naming the array, earlier
//! outputs kept).

mod common;

use common::{assert_bad_inputs, capped_arrays, f64s, phasedp, run_ok, summary_json, write_npz};
use phasedp::model::rows::{npz, RowProblem};

#[test]
fn cone_and_solve_of_a_problem_write_the_blocks_files_with_the_problem_in_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("capped.npz");
    write_npz(&file, &capped_arrays(|_, _, _| {}));
    run_ok(
        dir.path(),
        &[
            "cone",
            "--problem",
            "capped.npz",
            "--grid",
            "65x33",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let s = summary_json(&dir.path().join("out"));
    assert_eq!(s["command"], "cone");
    assert!(s.get("scenario").is_none());
    assert_eq!(s["problem"]["rows"], 3);
    assert_eq!(s["problem"]["stages"], 2);
    assert_eq!(s["problem"]["sha256"].as_str().unwrap().len(), 64);
    assert_eq!(s["grid"]["theta"][2], 65);
    // At rest at the start: |s̈| <= 1.
    assert_eq!(s["lower_at_start"], -1.0);
    assert_eq!(s["upper_at_start"], 1.0);
    for f in ["lower.npy", "upper.npy", "feasible.npy", "cone.png"] {
        assert!(dir.path().join("out").join(f).exists(), "{f}");
    }
    run_ok(
        dir.path(),
        &[
            "solve",
            "--problem",
            "capped.npz",
            "--grid",
            "257x129",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let s = summary_json(&dir.path().join("out"));
    // Rest to rest with a cap: 1/0.5 + 0.5/1 = 2.5 s; the grid's value is an upper bound.
    let v = s["start_cost_s"].as_f64().unwrap();
    assert!((2.5 - 1e-5..2.5 * 1.02).contains(&v), "V(start) {v}");
    assert_eq!(s["rollout"]["reached_goal"], true);
    let csv = std::fs::read_to_string(dir.path().join("out/trajectory.csv")).unwrap();
    assert!(csv.starts_with("t,s,s_dot,s_ddot"), "{}", &csv[..40]);
}

#[test]
fn bad_problem_files_are_refused_with_a_sentence_naming_the_array() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.npz");
    write_npz(&good, &capped_arrays(|_, _, _| {}));
    run_ok(
        dir.path(),
        &[
            "cone",
            "--problem",
            "good.npz",
            "--grid",
            "17x17",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let write = |name: &str, arrays: Vec<(&str, &str, Vec<usize>, Vec<u8>)>| {
        write_npz(&dir.path().join(name), &arrays);
    };
    write(
        "shape.npz",
        capped_arrays(|n, shape, data| {
            if n == "b" {
                shape[1] = 2;
                data.truncate(4);
            }
        }),
    );
    write(
        "nan.npz",
        capped_arrays(|n, _, data| {
            if n == "c" {
                data[4] = f64::NAN;
            }
        }),
    );
    write(
        "order.npz",
        capped_arrays(|n, _, data| {
            if n == "s" {
                data[1] = 0.0;
            }
        }),
    );
    // A start moving at 0.55 breaks the cap ṡ² <= 0.25, a row with a = 0.
    write(
        "outside.npz",
        capped_arrays(|n, _, data| {
            if n == "start" {
                data[1] = 0.55;
            }
        }),
    );
    // |s̈| <= 1 and s̈ >= 2: empty everywhere.
    write(
        "empty.npz",
        capped_arrays(|n, _, data| {
            if n == "c" {
                data[1] = 2.0;
                data[4] = 2.0;
            }
        }),
    );
    // A header that claims 10⁸ rows (and no data): refused from the header.
    let mut huge = capped_arrays(|_, _, _| {});
    huge[1] = ("a", "<f8", vec![1, 100_000_000], Vec::new());
    write("huge.npz", huge);
    let mut missing = capped_arrays(|_, _, _| {});
    missing.retain(|a| a.0 != "goal");
    write("missing.npz", missing);
    let mut unknown = capped_arrays(|_, _, _| {});
    unknown.push(("gaol", "<f8", vec![3], f64s(&[1.0, 0.0, 0.0])));
    write("unknown.npz", unknown);
    std::fs::write(dir.path().join("text.npz"), "not a zip").unwrap();
    let out = dir.path().join("out");
    assert_bad_inputs(
        dir.path(),
        &["solve", "--grid", "17x17", "--backend", "cpu", "--quiet"],
        &[
            (&["--problem", "shape.npz"], "array `b` has shape (2, 2)"),
            (&["--problem", "nan.npz"], "array `c` holds NaN"),
            (
                &["--problem", "order.npz"],
                "array `s` must be strictly increasing",
            ),
            (&["--problem", "outside.npz"], "outside the cone"),
            (&["--problem", "empty.npz"], "outside the cone"),
            (
                &["--problem", "huge.npz"],
                "array `a` has shape [1, 100000000]",
            ),
            (&["--problem", "missing.npz"], "has no array `goal`"),
            (&["--problem", "unknown.npz"], "array `gaol`"),
            (&["--problem", "text.npz"], "is not an .npz file"),
            (&["--problem", "absent.npz"], "absent.npz"),
            (
                &["--problem", "good.npz", "--set", "contact.friction=1"],
                "--set",
            ),
        ],
        Some(&out),
    );
    let o = phasedp(dir.path(), &["sweep", "--problem", "good.npz", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("`sweep`"));
}

#[test]
fn a_saved_problem_loads_back_and_solves_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("capped.npz");
    write_npz(&file, &capped_arrays(|_, _, _| {}));
    let loaded = npz::load(&file).unwrap().problem;
    let again = dir.path().join("again.npz");
    npz::save(&loaded, &again).unwrap();
    let reread: RowProblem = npz::load(&again).unwrap().problem;
    assert_eq!(reread, loaded);
    assert_eq!(reread.d, vec![0.0; 6]);
}

#[test]
fn reach_of_a_problem_gives_the_controllable_and_reachable_velocities_per_stage() {
    let dir = tempfile::tempdir().unwrap();
    write_npz(&dir.path().join("capped.npz"), &capped_arrays(|_, _, _| {}));
    run_ok(
        dir.path(),
        &[
            "reach",
            "--problem",
            "capped.npz",
            "--grid",
            "257x257",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    let out = dir.path().join("out");
    let s = summary_json(&out);
    assert_eq!(s["command"], "reach");
    assert_eq!(s["problem"]["rows"], 3);
    let text = std::fs::read_to_string(out.join("stage_sets.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("s,controllable_lo,controllable_hi,reachable_lo,reachable_hi")
    );
    // |s̈| <= 1, ṡ <= 0.5, rest at s = 0 and s = 1: from s the goal is reached from every ṡ up to
    // min(0.5, √(2(1 − s))), and from the start every ṡ up to min(0.5, √(2s)) is reached.
    let dv = 0.6 / 256.0;
    let mut checked = 0;
    for line in lines {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let s = v[0];
        if !(0.02..=0.98).contains(&s) {
            continue;
        }
        let control = 0.5f64.min((2.0 * (1.0 - s)).sqrt());
        let reached = 0.5f64.min((2.0 * s).sqrt());
        assert!(
            (v[2] - control).abs() <= 2.0 * dv,
            "s {s}: controllable up to {} vs {control}",
            v[2]
        );
        assert!(
            (v[4] - reached).abs() <= 2.0 * dv,
            "s {s}: reachable up to {} vs {reached}",
            v[4]
        );
        assert_eq!((v[1], v[3]), (0.0, 0.0), "s {s}");
        checked += 1;
    }
    assert!(checked > 200);
}
