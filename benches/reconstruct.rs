//! Benchmark of `reconstruct` on a generated ~200-frame clip (not a timed test; run with
//! `cargo bench --bench reconstruct`). Prints, from one run:
//! - orchestrator overhead = total wall time ÷ sum of the COLMAP children's wall times for the
//!   `egoloc` profile (target ≤ 1.02);
//! - `egoloc` vs `exhaustive`: wall time ratio and registered fraction.
//!
//! Both profiles get the same SIFT settings (`VQ3D_BENCH_FEATURES`, default 1024 features, at
//! the clip's 320×240) so that the comparison is between the matchers and mapper settings only.
//! `VQ3D_BENCH_FRAMES` (default 200) sets the clip length.

use std::path::Path;
use std::time::Instant;

use vq3d_colmap::pipeline::reconstruct::{ReconstructOptions, ReconstructReport, reconstruct};
use vq3d_colmap::synth::{SynthOptions, generate};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

async fn run(images: &Path, ws: &Path, profile: &str, features: usize) -> (ReconstructReport, f64) {
    let opts = ReconstructOptions {
        images: Some(images.to_path_buf()),
        workspace: ws.to_path_buf(),
        profile: profile.into(),
        extra_options: vec![(
            "feature_extractor".into(),
            "SiftExtraction.max_num_features".into(),
            features.to_string(),
        )],
        progress: false,
        ..Default::default()
    };
    let t0 = Instant::now();
    let report = reconstruct(&opts).await.unwrap_or_else(|e| panic!("{profile}: {e}"));
    (report, t0.elapsed().as_secs_f64())
}

#[tokio::main]
async fn main() {
    if std::process::Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("SKIP: colmap not found");
        return;
    }
    let frames = env_usize("VQ3D_BENCH_FRAMES", 200);
    let features = env_usize("VQ3D_BENCH_FEATURES", 1024);
    let tmp = tempfile::tempdir().unwrap();
    let clip = tmp.path().join("clip");
    let synth = SynthOptions { frames, width: 320, height: 240, seed: 7, ..Default::default() };
    generate(&synth, &clip).expect("synth");
    let images = clip.join("images");

    let (ego, ego_wall) = run(&images, &tmp.path().join("egoloc"), "egoloc", features).await;
    let (exh, exh_wall) = run(&images, &tmp.path().join("exhaustive"), "exhaustive", features).await;
    let m = |r: &ReconstructReport| r.model.clone().unwrap_or_default();
    let stages = |r: &ReconstructReport| {
        r.stages.iter().map(|s| format!("{} {:.1} s", s.name, s.wall_s)).collect::<Vec<_>>().join(", ")
    };
    println!("clip: {frames} frames 320x240, {features} SIFT features per image, {}", ego.colmap_version);
    println!(
        "egoloc:     wall {ego_wall:.1} s (report {:.1} s, children {:.1} s: {}); registered {}/{} = {:.3} in {} sub-model(s)",
        ego.total_wall_s,
        ego.children_wall_s,
        stages(&ego),
        m(&ego).registered_total,
        frames,
        m(&ego).fraction_posed,
        m(&ego).sub_models.len()
    );
    println!(
        "exhaustive: wall {exh_wall:.1} s (report {:.1} s, children {:.1} s: {}); registered {}/{} = {:.3} in {} sub-model(s)",
        exh.total_wall_s,
        exh.children_wall_s,
        stages(&exh),
        m(&exh).registered_total,
        frames,
        m(&exh).fraction_posed,
        m(&exh).sub_models.len()
    );
    println!(
        "orchestrator overhead (egoloc): total wall / children wall = {:.4} (target <= 1.02); exhaustive: {:.4}",
        ego_wall / ego.children_wall_s,
        exh_wall / exh.children_wall_s
    );
    println!(
        "egoloc vs exhaustive: wall time ratio exhaustive/egoloc = {:.2}x; registered fraction {:.3} vs {:.3}",
        exh_wall / ego_wall,
        m(&ego).fraction_posed,
        m(&exh).fraction_posed
    );
}
