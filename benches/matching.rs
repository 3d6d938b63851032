//! Benchmark of exact matching against COLMAP 3.8's own matcher (`cargo bench --bench
//! matching`, release). Each row extracts features once (`reconstruct`, which maps too), then
//! matches a copy of that workspace with `--exact-matching`, so both matching stages see the
//! same descriptors; it prints the matching stage's wall time of each and their ratio, the
//! matches and verified pairs, and what the mapper made of each database.
//!
//! Rows:
//! - `synth`: a generated clip (`VQ3D_BENCH_FRAMES`, default 240; 320×240, seed 7), profile
//!   `fast` (1,536 features, sequential pairs), one thread;
//! - `matterport`: the 35 real 1418×996 views of `../shared/fixtures/matterport/unict_3dscan_001`
//!   (skipped without them), profile `egoloc` (COLMAP's default 8,192 features), exhaustive
//!   pairs, `VQ3D_BENCH_THREADS` threads (default 2).
//!
//! `VQ3D_BENCH_SKIP=synth` or `=matterport` leaves a row out.

use std::path::{Path, PathBuf};

use vq3d_colmap::colmap::database::Database;
use vq3d_colmap::colmap::profile::Matcher;
use vq3d_colmap::pipeline::reconstruct::{ReconstructOptions, ReconstructReport, reconstruct};
use vq3d_colmap::synth::{SynthOptions, generate};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

struct Row {
    name: &'static str,
    images: PathBuf,
    profile: &'static str,
    matcher: Option<Matcher>,
    threads: usize,
}

fn stage_s(r: &ReconstructReport, name: &str) -> f64 {
    r.stages.iter().find(|s| s.name == name).map_or(f64::NAN, |s| s.wall_s)
}

/// (pairs with raw matches, raw matches, verified pairs, inliers) of a workspace's database.
fn counts(ws: &Path) -> (usize, usize, usize, usize) {
    let db = Database::open(&ws.join("database.db")).unwrap();
    let m = db.match_counts().unwrap();
    let g = db.two_view_geometry_counts().unwrap();
    let verified: Vec<_> = g.iter().filter(|p| p.rows > 0).collect();
    (
        m.iter().filter(|p| p.rows > 0).count(),
        m.iter().map(|p| p.rows).sum(),
        verified.len(),
        verified.iter().map(|p| p.rows).sum(),
    )
}

async fn run(row: &Row, ws: &Path, exact: bool) -> ReconstructReport {
    let opts = ReconstructOptions {
        images: Some(row.images.clone()),
        workspace: ws.to_path_buf(),
        profile: row.profile.into(),
        matcher: row.matcher,
        threads: Some(row.threads),
        exact_matching: exact,
        progress: false,
        ..Default::default()
    };
    reconstruct(&opts).await.unwrap_or_else(|e| panic!("{} (exact {exact}): {e}", row.name))
}

async fn bench(row: Row, tmp: &Path) {
    let colmap_ws = tmp.join(format!("{}-colmap", row.name));
    let exact_ws = tmp.join(format!("{}-exact", row.name));
    let load =
        || std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split(' ').next().unwrap_or("").to_string();
    let load0 = load();
    let colmap = run(&row, &colmap_ws, false).await;
    // The same features: the extraction stage is reused from the copy.
    std::fs::create_dir_all(&exact_ws).unwrap();
    for f in ["database.db", "manifest.json", "frames.json", "image_list.txt"] {
        std::fs::copy(colmap_ws.join(f), exact_ws.join(f)).unwrap();
    }
    let exact = run(&row, &exact_ws, true).await;
    assert!(exact.stages[0].reused, "{}: extraction was not reused", row.name);
    let load1 = load();
    let (cm, ce) = (stage_s(&colmap, "matcher"), stage_s(&exact, "matcher"));
    let native = exact.exact_matching.as_ref().map_or(f64::NAN, |e| e.seconds);
    println!(
        "{}: {} images, profile {}, {} thread(s), {}; load average {load0} → {load1}",
        row.name,
        exact.exact_matching.as_ref().map_or(0, |e| e.images),
        row.profile,
        row.threads,
        colmap.colmap_version
    );
    for (label, r, ws, s) in [("COLMAP matcher", &colmap, &colmap_ws, cm), ("exact matching", &exact, &exact_ws, ce)] {
        let (mp, m, vp, inl) = counts(ws);
        let model = r.model.clone().unwrap_or_default();
        println!(
            "  {label:15} matching {s:8.1} s | pairs with matches {mp}, matches {m}, verified pairs {vp}, inliers {inl} | mapper: {}/{} in {} sub-model(s)",
            model.registered_total,
            model.num_frames,
            model.sub_models.len()
        );
    }
    println!("  exact / COLMAP matching wall: {:.3} (native matching {native:.1} s of {ce:.1} s)", ce / cm);
}

#[tokio::main]
async fn main() {
    if std::process::Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("SKIP: colmap not found");
        return;
    }
    let skip = std::env::var("VQ3D_BENCH_SKIP").unwrap_or_default();
    let tmp = tempfile::tempdir().unwrap();
    if !skip.split(',').any(|s| s == "synth") {
        let frames = env_usize("VQ3D_BENCH_FRAMES", 240);
        let clip = tmp.path().join("clip");
        let synth = SynthOptions { frames, width: 320, height: 240, seed: 7, ..Default::default() };
        generate(&synth, &clip).expect("synth");
        let row = Row { name: "synth", images: clip.join("images"), profile: "fast", matcher: None, threads: 1 };
        bench(row, tmp.path()).await;
    }
    let mp = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/fixtures/matterport/unict_3dscan_001");
    if skip.split(',').any(|s| s == "matterport") {
    } else if !mp.is_dir() {
        eprintln!("SKIP matterport: {} not found", mp.display());
    } else {
        let images = mp.join("images");
        let threads = env_usize("VQ3D_BENCH_THREADS", 2);
        let row = Row { name: "matterport", images, profile: "egoloc", matcher: Some(Matcher::Exhaustive), threads };
        bench(row, tmp.path()).await;
    }
}
