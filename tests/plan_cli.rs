//! `phasedp plan` and `phasedp animate` through the built binary: files, headers, JSON fields,
//! pictures, and bad input.

mod common;

use common::{assert_bad_inputs, phasedp};
use std::path::Path;

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let be = |k: usize| u32::from_be_bytes(bytes[k..k + 4].try_into().unwrap());
    (be(16), be(20))
}

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

#[test]
fn plan_writes_every_file() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(dir.path(), &["plan", "--backend", "cpu", "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let s = summary(&out);
    assert_eq!(s["command"], "plan");
    let duration = s["duration_s"].as_f64().unwrap();
    assert!((duration - 0.241947).abs() / 0.241947 < 1e-4);
    assert!((s["switch"]["theta"].as_f64().unwrap() - 0.83758).abs() < 1e-4);
    assert!((s["switch"]["theta_dot"].as_f64().unwrap() - 14.2894).abs() < 1e-3);
    let check = &s["physics_check"];
    assert_eq!(check["passed"], true);
    // The five fractions and sweeps, the least palm acceleration, the palm near home.
    assert_eq!(check["members"], 7);
    assert_eq!(check["members_failed"], 0);
    assert!(check["max_theta_error_rad"].as_f64().unwrap() <= 1e-6);
    assert!(check["min_normal_force_n"].as_f64().unwrap() > 0.0);
    assert!(check["min_friction_margin"].is_number());
    assert_eq!(check["per_member"].as_array().unwrap().len(), 7);

    let (header, rows) = csv(&out.join("plan.csv"));
    assert_eq!(
        header,
        [
            "t",
            "theta",
            "theta_dot",
            "theta_ddot",
            "alpha",
            "beta_min",
            "beta_max",
            "mode"
        ]
    );
    let last: f64 = rows.last().unwrap()[0].parse().unwrap();
    assert!((last - duration).abs() < 1e-12);
    assert!(rows.iter().all(|r| r[7] == "stick"));
    // α = θ̈ · 4d/3 on every row, and β_min <= β_max.
    let d = 0.5 * 0.1f64.hypot(0.08);
    for r in rows.iter().step_by(97) {
        let v: Vec<f64> = r[..7].iter().map(|x| x.parse().unwrap()).collect();
        assert!((v[4] - v[3] * 4.0 * d / 3.0).abs() < 1e-9 * (1.0 + v[4].abs()));
        assert!(v[5] <= v[6] + 1e-9);
    }
    let (header, rows) = csv(&out.join("palm_family.csv"));
    assert_eq!(
        header,
        ["member", "t", "palm_x", "palm_y", "block_x", "block_y", "theta"]
    );
    let members: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(members.len(), 7);
    // The block's centre is d from the palm point under the pivot while rolling.
    for r in rows.iter().step_by(131) {
        let v: Vec<f64> = r[2..6].iter().map(|x| x.parse().unwrap()).collect();
        assert!(((v[2] - v[0]).hypot(v[3] - v[1]) - d).abs() < 1e-12);
    }
    assert_eq!(png_size(&out.join("plan.png")), (1200, 820));
    assert_eq!(png_size(&out.join("palm_family.png")), (1400, 1000));
}

#[test]
fn plan_with_a_duration_and_a_schedule_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("schedule.csv"),
        "t,fraction\n0,0.1\n1.0,0.9\n2.0,0.3\n",
    )
    .unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "plan",
            "--duration",
            "2.5",
            "--family",
            "3",
            "--schedule",
            "schedule.csv",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&dir.path().join("out"));
    assert!((s["duration_s"].as_f64().unwrap() - 2.5).abs() < 1e-6);
    assert_eq!(s["plan"]["kind"], "fixed_duration");
    assert!(s["plan"]["integration_error_s"].as_f64().unwrap() < 1e-6);
    assert_eq!(s["physics_check"]["members"], 6);
    assert_eq!(s["physics_check"]["passed"], true);
    assert_eq!(s["family"][3]["name"], "least palm acceleration");
    assert_eq!(s["family"][4]["name"], "palm near home");
    assert_eq!(s["family"][5]["name"], "β from schedule file");
}

#[test]
fn plan_with_sliding_slips_where_planned() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "plan",
            "--slide",
            "--family",
            "1",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let s = summary(&out);
    let slide = &s["slide"];
    assert!(slide.is_object());
    let (t0, t1) = (
        slide["t_start_s"].as_f64().unwrap(),
        slide["t_stop_s"].as_f64().unwrap(),
    );
    let members = s["physics_check"]["per_member"].as_array().unwrap();
    let sliding = members.iter().find(|m| m["name"] == "sliding").unwrap();
    assert_eq!(sliding["passed"], true);
    assert!(sliding["slip_knots"].as_u64().unwrap() > 0);
    let (_, rows) = csv(&out.join("plan.csv"));
    for r in &rows {
        let t: f64 = r[0].parse().unwrap();
        if r[7] == "slip" {
            assert!(t >= t0 && t <= t1, "slip at {t} outside [{t0}, {t1}]");
        }
    }
    assert!(rows.iter().any(|r| r[7] == "slip"));
}

#[test]
fn plan_bad_input_exits_2_and_keeps_earlier_output() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &["plan", "--family", "1", "--backend", "cpu", "--quiet"],
    );
    assert!(o.status.success());
    std::fs::write(dir.path().join("outside.csv"), "0,0.5\n0.1,1.5\n").unwrap();
    std::fs::write(dir.path().join("unsorted.csv"), "0,0.5\n0.2,0.6\n0.1,0.7\n").unwrap();
    std::fs::write(dir.path().join("words.csv"), "0,0.5\nsoon,0.6\n").unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--duration", "0.1"], "T* = 0.24"),
        (&["--duration", "-1"], "--duration"),
        (&["--duration", "nan"], "--duration"),
        (&["--schedule", "outside.csv"], "[0, 1]"),
        (&["--schedule", "unsorted.csv"], "increase"),
        (&["--schedule", "words.csv"], "two numbers"),
        (&["--schedule", "missing.csv"], "missing.csv"),
        (&["--family", "0"], "--family"),
        (&["--set", "contact.friction=-2"], "contact.friction"),
    ];
    assert_bad_inputs(
        dir.path(),
        &["plan", "--backend", "cpu", "--quiet"],
        cases,
        Some(&dir.path().join("out")),
    );
}

#[test]
fn animate_writes_a_looping_gif() {
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "animate",
            "--slowdown",
            "2",
            "--fps",
            "10",
            "--family",
            "3",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let gif = std::fs::read(out.join("plan.gif")).unwrap();
    assert_eq!(&gif[..6], b"GIF89a");
    let s = summary(&out);
    assert_eq!(s["command"], "animate");
    // Without --duration, animate plans twice the optimum.
    assert!((s["duration_s"].as_f64().unwrap() / 0.241947 - 2.0).abs() < 1e-3);
    let frames = s["animation"]["frames"].as_u64().unwrap();
    assert!(frames >= 9, "{frames} frames");
    assert_eq!(s["animation"]["members_shown"].as_array().unwrap().len(), 3);
    let o = phasedp(dir.path(), &["animate", "--fps", "0", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn no_plan_is_a_result_not_an_error() {
    // μ below l/w = 1.25: the block cannot be tipped from rest at all.
    let dir = tempfile::tempdir().unwrap();
    let o = phasedp(
        dir.path(),
        &[
            "plan",
            "--set",
            "contact.friction=1.2",
            "--grid",
            "129x129",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("out");
    let s = summary(&out);
    assert!(s["duration_s"].is_null());
    assert!(s["no_plan_reason"]
        .as_str()
        .unwrap()
        .contains("cannot be reached"));
    assert!(s["physics_check"]["passed"].is_null());
    for f in ["plan.csv", "palm_family.csv", "plan.png", "palm_family.png"] {
        assert!(out.join(f).exists(), "{f}");
    }
    // A duration cannot be met either: that is the user's value, exit 2.
    let o = phasedp(
        dir.path(),
        &[
            "plan",
            "--set",
            "contact.friction=1.2",
            "--duration",
            "1",
            "--backend",
            "cpu",
            "--quiet",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
}
