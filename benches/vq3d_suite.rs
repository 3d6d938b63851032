//! The hard VQ3D suite at its full size (`cargo bench --bench vq3d_suite`): `vq3d-colmap demo
//! --suite hard` with six clips of 480 frames (seeds 61–66; `synth --preset hard --revisits
//! --breaks 4 --depth-error 1`, one break per 120 frames; 320×240, ten queries each), every row end to end with the real
//! COLMAP 3.8 and pycolmap 4.2.1 (see `vq3d_colmap::demo::suite`). Prints the table, then what
//! the acceptance compares: *ours* against *the method* measured in the same run (QwP points
//! and Succ), and the load average before and after.
//!
//! `VQ3D_BENCH_CLIPS` and `VQ3D_BENCH_FRAMES` change the size; `VQ3D_BENCH_DIR` (default
//! `target/bench-vq3d-suite`) keeps the clips and workspaces, so a rerun only scores again.
//! About 8–10 minutes per 480-frame clip on an idle 2-core machine.

use std::process::Command;
use std::time::Instant;

const BIN: &str = env!("CARGO_BIN_EXE_vq3d-colmap");

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

fn main() {
    if Command::new("colmap").arg("-h").output().is_err() {
        println!("vq3d_suite: skipped: no `colmap` on PATH (bash docker/install-deps.sh)");
        return;
    }
    let clips = std::env::var("VQ3D_BENCH_CLIPS").unwrap_or_else(|_| "6".into());
    let frames = std::env::var("VQ3D_BENCH_FRAMES").unwrap_or_else(|_| "480".into());
    let dir = std::env::var("VQ3D_BENCH_DIR").unwrap_or_else(|_| "target/bench-vq3d-suite".into());
    let commit = Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!("vq3d suite: {clips} clips x {frames} frames, commit {commit}; load before: {}", load());
    let t0 = Instant::now();
    let out = Command::new(BIN)
        .args(["demo", "--suite", "hard", "--clips", &clips, "--frames", &frames, "--out", &dir, "--json"])
        .stderr(std::process::Stdio::inherit())
        .output()
        .expect("running vq3d-colmap demo --suite hard");
    assert!(out.status.success(), "demo --suite hard failed");
    let wall = t0.elapsed().as_secs_f64();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the suite's JSON");
    let table = std::fs::read_to_string(std::path::Path::new(&dir).join("table.md")).unwrap_or_default();
    println!("\n{table}");
    let rows = v["rows"].as_array().cloned().unwrap_or_default();
    let find = |prefix: &str| rows.iter().find(|r| r["name"].as_str().is_some_and(|n| n.starts_with(prefix))).cloned();
    let (Some(method), Some(ours)) = (find("the method"), find("ours")) else {
        panic!("the suite has no method or ours row");
    };
    let f = |r: &serde_json::Value, k: &str| r["scores"][k].as_f64().unwrap_or(f64::NAN);
    println!(
        "ours against the method, same run: QwP {:.1}% vs {:.1}% ({:+.1} points; target >= +20), Succ {:.1}% vs {:.1}% ({:+.1} points; target > 0)",
        f(&ours, "qwp"),
        f(&method, "qwp"),
        f(&ours, "qwp") - f(&method, "qwp"),
        f(&ours, "succ"),
        f(&method, "succ"),
        f(&ours, "succ") - f(&method, "succ"),
    );
    let range = &method["registered_range"];
    println!(
        "the method's COLMAP 3.8 egoloc registered {:.1}-{:.1}% of a clip (target: every clip within 50-90%)",
        range[0].as_f64().unwrap_or(f64::NAN) * 100.0,
        range[1].as_f64().unwrap_or(f64::NAN) * 100.0
    );
    println!("{} queries; wall {wall:.0} s; load after: {}", v["queries"], load());
}
