//! Every command's summary.json and file list, key by key, against the ones recorded in
//! `tests/summaries/` by the code before the summaries became typed structs (commit 732c8f7):
//! each command on two blocks and, where it takes one, two problems of rows. Timings, the
//! version and the machine's thread count aside, every key, every value's type, every string
//! and flag must be what was recorded, and every number within 1e-6 relative (an exact solver's
//! last bits may move with a compiler's; a renamed key or a changed figure may not).
//!
//! Where a change means a summary to change (a new key, a better solver), record anew with
//! `PHASEDP_RECORD_SUMMARIES=1 cargo test --release --test summaries` and say why in the commit.

mod common;

use common::{capped_arrays, run_ok, write_npz};
use serde_json::Value;
use std::path::Path;

/// The second block: shorter and wider, on less friction, with a weaker palm.
const OTHER_BLOCK: &[&str] = &[
    "--set",
    "block.length=0.09",
    "--set",
    "block.width=0.075",
    "--set",
    "contact.friction=1.4",
    "--set",
    "palm.max_accel=[14.0,9.0]",
];

/// The commands, each with its arguments (after the scenario's or problem's).
const BLOCK_COMMANDS: &[(&str, &[&str])] = &[
    ("cone", &["cone"]),
    ("solve", &["solve"]),
    ("solve_vi", &["solve", "--method", "value-iteration"]),
    ("solve_extrapolate", &["solve", "--extrapolate"]),
    ("reach", &["reach"]),
    ("sweep", &["sweep", "--vary", "contact.friction=1.1:1.5:3"]),
    ("plan", &["plan", "--family", "3"]),
    (
        "plan_duration",
        &["plan", "--family", "2", "--duration", "0.4"],
    ),
    ("plan_slide", &["plan", "--family", "2", "--slide"]),
    ("animate", &["animate", "--family", "2", "--fps", "5"]),
    ("execute", &["execute", "--family", "2", "--trials", "2"]),
];

const PROBLEM_COMMANDS: &[(&str, &[&str])] = &[
    ("cone", &["cone"]),
    ("solve", &["solve"]),
    ("reach", &["reach"]),
    ("plan", &["plan"]),
];

/// Keys whose values depend on the machine or the build, not on the inputs.
fn machine_dependent(path: &str) -> bool {
    path.starts_with("timings_s")
        || path == "version"
        || path == "backend.threads"
        || path.ends_with("timings_s")
        || path.contains(".timings_s.")
}

/// The differences between `got` and `want` under `path`, one line each.
fn differences(path: &str, got: &Value, want: &Value, out: &mut Vec<String>) {
    if machine_dependent(path) {
        return;
    }
    match (got, want) {
        (Value::Object(g), Value::Object(w)) => {
            for k in w.keys().filter(|k| !g.contains_key(*k)) {
                out.push(format!("{path}.{k}: missing"));
            }
            for k in g.keys().filter(|k| !w.contains_key(*k)) {
                out.push(format!("{path}.{k}: not recorded"));
            }
            for (k, gv) in g {
                if let Some(wv) = w.get(k) {
                    let sub = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    differences(&sub, gv, wv, out);
                }
            }
        }
        (Value::Array(g), Value::Array(w)) => {
            if g.len() != w.len() {
                out.push(format!("{path}: {} items, recorded {}", g.len(), w.len()));
            } else {
                for (i, (gv, wv)) in g.iter().zip(w).enumerate() {
                    differences(&format!("{path}[{i}]"), gv, wv, out);
                }
            }
        }
        (Value::Number(g), Value::Number(w)) => {
            let (g, w) = (g.as_f64().unwrap(), w.as_f64().unwrap());
            if (g - w).abs() > 1e-6 * w.abs().max(1e-9) {
                out.push(format!("{path}: {g}, recorded {w}"));
            }
        }
        (g, w) if g != w => out.push(format!("{path}: {g}, recorded {w}")),
        _ => {}
    }
}

/// The summary and the sorted file names of one run, as one JSON value.
fn run(dir: &Path, args: &[&str]) -> Value {
    let out = dir.join("out");
    let _ = std::fs::remove_dir_all(&out);
    let mut all = args.to_vec();
    all.extend_from_slice(&["--backend", "cpu", "--quiet", "--out", "out"]);
    run_ok(dir, &all);
    let mut files: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    serde_json::json!({ "files": files, "summary": common::summary_json(&out) })
}

/// Runs every case and compares (or, under `PHASEDP_RECORD_SUMMARIES=1`, records) each.
fn check(cases: Vec<(String, Vec<String>)>) {
    let record = std::env::var("PHASEDP_RECORD_SUMMARIES").is_ok_and(|v| v == "1");
    let recorded = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/summaries");
    let dir = tempfile::tempdir().unwrap();
    write_npz(&dir.path().join("capped.npz"), &capped_arrays(|_, _, _| {}));
    // The second problem: a tighter speed cap and an acceleration bound of 0.6.
    write_npz(
        &dir.path().join("tight.npz"),
        &capped_arrays(|name, _, data| match name {
            "c" => data.copy_from_slice(&[-0.6, -0.6, -0.16, -0.6, -0.6, -0.16]),
            "sdot_range" => data[1] = 0.5,
            _ => {}
        }),
    );
    let mut failures = Vec::new();
    for (name, args) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let got = run(dir.path(), &args);
        let file = recorded.join(format!("{name}.json"));
        if record {
            std::fs::create_dir_all(&recorded).unwrap();
            std::fs::write(&file, serde_json::to_string_pretty(&got).unwrap() + "\n").unwrap();
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| {
            panic!(
                "{}: {e} (record with PHASEDP_RECORD_SUMMARIES=1)",
                file.display()
            )
        });
        let want: Value = serde_json::from_str(&text).unwrap();
        let mut diffs = Vec::new();
        differences("", &got, &want, &mut diffs);
        if !diffs.is_empty() {
            failures.push(format!("{name} ({args:?}):\n  {}", diffs.join("\n  ")));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

#[test]
fn every_block_commands_summary_is_what_was_recorded() {
    let mut cases = Vec::new();
    for (block, scenario) in [("canonical", &[][..]), ("other", OTHER_BLOCK)] {
        for (name, args) in BLOCK_COMMANDS {
            let mut all = strings(&args[..1]);
            all.extend(strings(scenario));
            all.extend(strings(&["--grid", "65x65"]));
            all.extend(strings(&args[1..]));
            cases.push((format!("{block}_{name}"), all));
        }
    }
    check(cases);
}

#[test]
fn every_problem_commands_summary_is_what_was_recorded() {
    let mut cases = Vec::new();
    for problem in ["capped", "tight"] {
        for (name, args) in PROBLEM_COMMANDS {
            let mut all = strings(args);
            all.extend(strings(&["--problem", &format!("{problem}.npz")]));
            cases.push((format!("problem_{problem}_{name}"), all));
        }
    }
    check(cases);
}
