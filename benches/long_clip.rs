//! End-to-end benchmark of a long clip, images to merged models (`cargo bench --bench
//! long_clip`), with the real COLMAP 3.8 binary and the real pycolmap 4.2.1. For each size in
//! `VQ3D_BENCH_FRAMES` (default `960,2400`) a synthetic clip (`synth --seed 40 --frames N`;
//! `VQ3D_BENCH_WIDTH`, default 320, height ¾ of it) and three rows, each
//! from the images in a fresh workspace:
//! - `long-auto`: `reconstruct --profile long` with no `--engine` (auto: pycolmap here);
//! - `long-colmap`: the same with `--engine colmap` (COLMAP 3.8, the method's binary);
//! - `pycolmap-own`: pycolmap's own pipeline as a user would script it, `extract_features`
//!   (one camera for the clip), `match_sequential` and `incremental_mapping`, all with
//!   pycolmap's defaults: the accuracy reference.
//!
//! Per row: wall per stage (extraction, matching, mapping), peak RSS of the whole process tree
//! (the sum over the row's live processes, sampled every 0.2 s), registered fraction,
//! sub-models, centre RMSE after a similarity per sub-model. Then per size the ratios the
//! targets name (long-auto against pycolmap-own and against long-colmap: wall, registered
//! points, RMSE), and the growth of each row's wall per doubling of the clip.
//! `VQ3D_BENCH_ROWS=long-auto` (comma-separated) runs only those rows; `VQ3D_BENCH_DIR`
//! (default `target/bench-long-clip`) holds the clips and workspaces. Prints the load average
//! before and after every row.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Instant;

use vq3d_colmap::pipeline::reconstruct::frames::map_image_folder;
use vq3d_colmap::pipeline::reconstruct::ground_truth::{GroundTruth, compare_to_ground_truth};

const BIN: &str = env!("CARGO_BIN_EXE_vq3d-colmap");

/// pycolmap's own pipeline, defaults everywhere but one camera for the clip (a video's frames
/// share their camera; COLMAP's default would give each frame its own).
const OWN_PIPELINE: &str = r#"
import json, sys, time, pycolmap
db, images, out = sys.argv[1], sys.argv[2], sys.argv[3]
t = {}
t0 = time.time()
pycolmap.extract_features(db, images, camera_mode=pycolmap.CameraMode.SINGLE, device=pycolmap.Device.cpu)
t["extraction"] = time.time() - t0
t0 = time.time()
pycolmap.match_sequential(db, device=pycolmap.Device.cpu)
t["matching"] = time.time() - t0
t0 = time.time()
recs = pycolmap.incremental_mapping(db, images, out)
t["mapping"] = time.time() - t0
print("VQ3D-BENCH " + json.dumps(t), flush=True)
"#;

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().trim().to_string()
}

/// Resident bytes of `root` and all its descendants now (from /proc; processes that end while
/// being read are skipped).
fn tree_rss(root: u32) -> u64 {
    let mut parent: HashMap<u32, u32> = HashMap::new();
    let mut rss: HashMap<u32, u64> = HashMap::new();
    let page = 4096u64;
    let Ok(dir) = std::fs::read_dir("/proc") else { return 0 };
    for e in dir.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // Fields after the command's closing parenthesis: state, ppid, …
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else { continue };
        let f: Vec<&str> = rest.split_whitespace().collect();
        let (Some(ppid), Some(pages)) =
            (f.get(1).and_then(|v| v.parse().ok()), f.get(21).and_then(|v| v.parse::<u64>().ok()))
        else {
            continue;
        };
        parent.insert(pid, ppid);
        rss.insert(pid, pages * page);
    }
    let in_tree = |mut p: u32| {
        for _ in 0..64 {
            if p == root {
                return true;
            }
            match parent.get(&p) {
                Some(&q) if q != 0 => p = q,
                _ => return false,
            }
        }
        false
    };
    rss.iter().filter(|(p, _)| in_tree(**p)).map(|(_, r)| r).sum()
}

/// Runs `cmd` to the end, sampling its process tree's RSS; returns (stdout, peak bytes, wall s).
fn run_sampled(mut cmd: Command, log: &Path) -> (String, u64, f64) {
    let t0 = Instant::now();
    let err = std::fs::File::create(log).unwrap();
    let child = cmd.stdout(Stdio::piped()).stderr(err).spawn().unwrap();
    let pid = child.id();
    let (done, peak) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicU64::new(0)));
    let sampler = {
        let (done, peak) = (done.clone(), peak.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                peak.fetch_max(tree_rss(pid), Ordering::Relaxed);
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
        })
    };
    let out = child.wait_with_output().unwrap();
    done.store(true, Ordering::Relaxed);
    sampler.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{cmd:?} failed ({}); log {}", out.status, log.display());
    (stdout, peak.load(Ordering::Relaxed), t0.elapsed().as_secs_f64())
}

struct Row {
    frames: usize,
    method: &'static str,
    /// Extraction, matching, mapping (s).
    stages: [f64; 3],
    wall_s: f64,
    peak_gb: f64,
    registered: f64,
    submodels: usize,
    rmse_mm: f64,
}

fn measure(
    frames: usize,
    method: &'static str,
    stages: [f64; 3],
    wall_s: f64,
    peak: u64,
    sparse: &Path,
    clip: &Path,
) -> Row {
    let images = clip.join("images");
    let map = map_image_folder(&images, 1).unwrap();
    let gt = GroundTruth::read(&clip.join("gt/poses.json")).unwrap();
    let stats = vq3d_colmap::pipeline::reconstruct::stats::model_stats(sparse, map.frames.len()).unwrap();
    let g = compare_to_ground_truth(sparse, &map, &gt).unwrap();
    Row {
        frames,
        method,
        stages,
        wall_s,
        peak_gb: peak as f64 / 1e9,
        registered: stats.fraction_posed,
        submodels: stats.sub_models.len(),
        rmse_mm: g.centre_rmse.map_or(f64::NAN, |r| r * 1000.0),
    }
}

fn reconstruct_row(frames: usize, method: &'static str, clip: &Path, ws: &Path, engine: Option<&str>) -> Row {
    let _ = std::fs::remove_dir_all(ws);
    let mut cmd = Command::new(BIN);
    cmd.args(["reconstruct", "--images"]).arg(clip.join("images")).arg("--workspace").arg(ws);
    cmd.args(["--profile", "long", "--threads", "2", "--no-progress"]);
    if let Some(e) = engine {
        cmd.args(["--engine", e]);
    }
    let (_, peak, wall) = run_sampled(cmd, &ws.with_extension("log"));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(ws.join("report.json")).unwrap()).unwrap();
    let stage = |n: &str| {
        r["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == n)
            .and_then(|s| s["wall_s"].as_f64())
            .unwrap_or(0.0)
    };
    println!("  {method}: engine {} ({})", r["engine"], r["engine_reason"]);
    measure(
        frames,
        method,
        [stage("feature_extractor"), stage("matcher"), stage("mapper")],
        wall,
        peak,
        &ws.join("sparse"),
        clip,
    )
}

fn own_row(frames: usize, clip: &Path, ws: &Path, python: &Path) -> Row {
    let _ = std::fs::remove_dir_all(ws);
    std::fs::create_dir_all(ws.join("sparse")).unwrap();
    let script = ws.join("own.py");
    std::fs::write(&script, OWN_PIPELINE).unwrap();
    let mut cmd = Command::new(python);
    cmd.arg(&script).arg(ws.join("database.db")).arg(clip.join("images")).arg(ws.join("sparse"));
    let (stdout, peak, wall) = run_sampled(cmd, &ws.with_extension("log"));
    let line = stdout.lines().find_map(|l| l.strip_prefix("VQ3D-BENCH ")).expect("the script's timing line");
    let t: HashMap<String, f64> = serde_json::from_str(line).unwrap();
    measure(
        frames,
        "pycolmap-own",
        [t["extraction"], t["matching"], t["mapping"]],
        wall,
        peak,
        &ws.join("sparse"),
        clip,
    )
}

fn print_row(r: &Row) {
    println!(
        "| {} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.2} | {:.1}% | {} | {:.1} |",
        r.frames,
        r.method,
        r.stages[0],
        r.stages[1],
        r.stages[2],
        r.wall_s,
        r.peak_gb,
        r.registered * 100.0,
        r.submodels,
        r.rmse_mm
    );
}

fn main() {
    let sizes: Vec<usize> = std::env::var("VQ3D_BENCH_FRAMES")
        .unwrap_or_else(|_| "960,2400".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let width: u32 = std::env::var("VQ3D_BENCH_WIDTH").ok().and_then(|v| v.parse().ok()).unwrap_or(320);
    let height = width * 3 / 4;
    let rows_wanted: Vec<String> = std::env::var("VQ3D_BENCH_ROWS")
        .unwrap_or_else(|_| "long-auto,long-colmap,pycolmap-own".into())
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let want = |m: &str| rows_wanted.iter().any(|w| w == m);
    let root = PathBuf::from(std::env::var("VQ3D_BENCH_DIR").unwrap_or_else(|_| "target/bench-long-clip".into()));
    std::fs::create_dir_all(&root).unwrap();
    let python = vq3d_colmap::engine::pycolmap::python_path(None);
    let commit = Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    println!("long-clip bench, {width}x{height}, commit {commit}; load before: {}", load());
    let mut rows: Vec<Row> = Vec::new();
    for &n in &sizes {
        let clip = root.join(format!("clip-{n}-{width}"));
        let seed = 40;
        if !clip.join("gt/poses.json").exists() {
            let st = Command::new(BIN)
                .args(["synth", "--out"])
                .arg(&clip)
                .args(["--frames", &n.to_string(), "--width", &width.to_string(), "--height", &height.to_string()])
                .args(["--seed", &seed.to_string()])
                .stdout(Stdio::null())
                .status()
                .unwrap();
            assert!(st.success(), "synth failed");
        }
        println!("{n} frames (synth --frames {n} --width {width} --height {height} --seed {seed})");
        for method in ["long-auto", "long-colmap", "pycolmap-own"] {
            if !want(method) {
                continue;
            }
            let ws = root.join(format!("ws-{n}-{width}-{method}"));
            let row = match method {
                "long-auto" => reconstruct_row(n, "long-auto", &clip, &ws, None),
                "long-colmap" => reconstruct_row(n, "long-colmap", &clip, &ws, Some("colmap")),
                _ => own_row(n, &clip, &ws, &python),
            };
            println!("  {method} done in {:.0} s; load: {}", row.wall_s, load());
            rows.push(row);
        }
    }
    println!(
        "\n| frames | row | extraction s | matching s | mapping s | wall s | peak RSS GB | registered | models | centre RMSE mm |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        print_row(r);
    }
    let find = |n: usize, m: &str| rows.iter().find(|r| r.frames == n && r.method == m);
    for &n in &sizes {
        let Some(a) = find(n, "long-auto") else { continue };
        let best = rows.iter().filter(|r| r.frames == n).map(|r| r.registered).fold(0.0, f64::max);
        println!("{n} frames: long-auto registered {:+.1} points against the best row", (a.registered - best) * 100.0);
        for other in ["pycolmap-own", "long-colmap"] {
            if let Some(o) = find(n, other) {
                println!(
                    "  long-auto / {other}: wall {:.2}x, centre RMSE {:.2}x, registered {:+.1} points",
                    a.wall_s / o.wall_s,
                    a.rmse_mm / o.rmse_mm,
                    (a.registered - o.registered) * 100.0
                );
            }
        }
    }
    for m in ["long-auto", "long-colmap", "pycolmap-own"] {
        let walls: Vec<(usize, f64)> = rows.iter().filter(|r| r.method == m).map(|r| (r.frames, r.wall_s)).collect();
        for w in walls.windows(2) {
            let ((n0, t0), (n1, t1)) = (w[0], w[1]);
            let doublings = (n1 as f64 / n0 as f64).log2();
            println!(
                "{m}: growth per doubling {:.2}x ({n0} -> {n1} frames: {:.0} -> {:.0} s)",
                (t1 / t0).powf(1.0 / doublings),
                t0,
                t1
            );
        }
    }
    println!("load after: {}", load());
}
