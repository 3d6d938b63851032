//! Benchmark of the two engines (not a timed test; `cargo bench --bench engines`, release):
//! COLMAP 3.8's CLI and pycolmap 4.2.1 (`reconstruct --engine pycolmap`), on synthetic 320×240
//! clips of `VQ3D_BENCH_FRAMES` frames (comma-separated, default `60,480`), one row per engine
//! × profile — 3.8 `fast`, 3.8 `egoloc`, pycolmap `fast`, pycolmap `egoloc`, pycolmap `global` —
//! all rows of a clip in one run, one after the other, on the same frames: wall time per stage
//! (features, matching, mapping), registered fraction, camera-centre RMSE after a similarity
//! per sub-model (against the synth's ground truth), and each pycolmap row's wall as a ratio of
//! the 3.8 row with the same profile (`global` against 3.8 `egoloc`, the method's baseline).
//! The machine's load (`uptime`) is printed before and after.
//!
//! The pycolmap interpreter: `VQ3D_PYCOLMAP_PYTHON` or the install script's venv.

use std::path::Path;
use std::time::Instant;

use vq3d_colmap::engine::Engine;
use vq3d_colmap::pipeline::reconstruct::{ReconstructOptions, ReconstructReport, reconstruct};
use vq3d_colmap::synth::{SynthOptions, generate};

const ROWS: [(Engine, &str); 5] = [
    (Engine::Colmap, "fast"),
    (Engine::Colmap, "egoloc"),
    (Engine::Pycolmap, "fast"),
    (Engine::Pycolmap, "egoloc"),
    (Engine::Pycolmap, "global"),
];

fn uptime() -> String {
    std::process::Command::new("uptime")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default()
}

async fn run(clip: &Path, ws: &Path, engine: Engine, profile: &str) -> (ReconstructReport, f64) {
    let opts = ReconstructOptions {
        images: Some(clip.join("images")),
        workspace: ws.to_path_buf(),
        profile: profile.into(),
        engine,
        ground_truth: Some(clip.join("gt/poses.json")),
        progress: false,
        ..Default::default()
    };
    let t0 = Instant::now();
    let report = reconstruct(&opts).await.unwrap_or_else(|e| panic!("{engine} {profile}: {e}"));
    (report, t0.elapsed().as_secs_f64())
}

#[tokio::main]
async fn main() {
    if std::process::Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("SKIP: colmap not found");
        return;
    }
    let py = vq3d_colmap::engine::pycolmap::python_path(None);
    if vq3d_colmap::engine::pycolmap::Pycolmap::detect(&py).await.is_err() {
        eprintln!("SKIP: pycolmap not importable by {}", py.display());
        return;
    }
    let sizes: Vec<usize> = std::env::var("VQ3D_BENCH_FRAMES")
        .unwrap_or_else(|_| "60,480".into())
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    println!("load before: {}", uptime());
    for frames in sizes {
        let tmp = tempfile::tempdir().unwrap();
        let clip = tmp.path().join("clip");
        let synth = SynthOptions { frames, width: 320, height: 240, seed: 11, ..Default::default() };
        generate(&synth, &clip).expect("synth");
        println!("\n{frames} frames, 320x240, default SIFT, default camera (one SIMPLE_RADIAL):");
        println!(
            "| engine | profile | features s | matching s | mapping s | wall s | registered | centre RMSE m (% of path) | wall ratio |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        let mut walls: Vec<(Engine, &str, f64)> = Vec::new();
        for (engine, profile) in ROWS {
            let ws = tmp.path().join(format!("{engine}-{profile}"));
            let (r, wall) = run(&clip, &ws, engine, profile).await;
            let stage = |n: &str| r.stages.iter().find(|s| s.name == n).map_or(0.0, |s| s.wall_s);
            let m = r.model.clone().unwrap_or_default();
            let (rmse, pct) = r
                .ground_truth
                .as_ref()
                .and_then(|g| Some((g.centre_rmse?, 100.0 * g.centre_rmse_fraction_of_path?)))
                .unwrap_or((f64::NAN, f64::NAN));
            let base = match (engine, profile) {
                (Engine::Pycolmap, "global") => "egoloc",
                (_, p) => p,
            };
            let ratio = walls
                .iter()
                .find(|(e, p, _)| *e == Engine::Colmap && *p == base)
                .filter(|_| engine == Engine::Pycolmap)
                .map(|(_, _, w)| format!("{:.2}x of 3.8 {base}", wall / w))
                .unwrap_or_else(|| "baseline".into());
            println!(
                "| {} | {profile} | {:.1} | {:.1} | {:.1} | {wall:.1} | {}/{frames} = {:.3} ({} sub-models) | {rmse:.4} ({pct:.3}%) | {ratio} |",
                r.colmap_version,
                stage("feature_extractor"),
                stage("matcher"),
                stage("mapper"),
                m.registered_total,
                m.fraction_posed,
                m.sub_models.len(),
            );
            walls.push((engine, profile, wall));
        }
        println!("load after {frames} frames: {}", uptime());
    }
}
