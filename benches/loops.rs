//! Benchmark of loop-closure pairs and of `synth --preset hard` against real COLMAP 3.8 (one
//! run, not a timed test: `cargo bench --bench loops`). Prints:
//! - `--preset hard` calibration: a 300-frame 320×240 clip (`VQ3D_BENCH_HARD_FRAMES`) through
//!   `reconstruct --profile egoloc`: registered fraction (the preset's window is 50–90%);
//! - a 480-frame `--revisits --preset hard` clip (`VQ3D_BENCH_FRAMES`, rooms A B C A B: four
//!   breaks, two returns) three ways, all from the same feature extraction: sequential matching
//!   alone; sequential + `--loop-pairs 3`; sequential with COLMAP's loop detection and a tree
//!   that `colmap vocab_tree_builder` built from the same clip's database. For each: seconds of
//!   matching (and of the loop stage / the tree build), sub-models, registered fraction, centre
//!   RMSE after a similarity per sub-model (% of the path), revisits joined (a later visit of a
//!   room in one sub-model with an earlier visit), and the VQ3D rows' QwP and Succ through
//!   `register` → `localize` → `evaluate`.
//!
//! `VQ3D_BENCH_PARTS=hard,revisits` chooses the parts (default both).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use vq3d_colmap::colmap::model::read_sparse;
use vq3d_colmap::pipeline::reconstruct::{ReconstructOptions, ReconstructReport, reconstruct};
use vq3d_colmap::poses::frame_index_from_name;
use vq3d_colmap::synth::{Preset, SynthOptions, generate};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_vq3d-colmap")
}

fn hard(frames: usize, seed: u64, breaks: usize, revisits: bool) -> SynthOptions {
    let mut o = SynthOptions {
        frames,
        width: 320,
        height: 240,
        seed,
        breaks,
        revisits,
        queries: 8,
        baseline_coverage: 0.1,
        ..Default::default()
    };
    Preset::Hard.apply(&mut o);
    o
}

async fn run(opts: ReconstructOptions) -> (ReconstructReport, f64) {
    let t0 = Instant::now();
    let r = reconstruct(&opts).await.unwrap_or_else(|e| panic!("{}: {e}", opts.workspace.display()));
    (r, t0.elapsed().as_secs_f64())
}

fn base_opts(images: &Path, ws: &Path, gt: &Path) -> ReconstructOptions {
    ReconstructOptions {
        images: Some(images.to_path_buf()),
        workspace: ws.to_path_buf(),
        profile: "egoloc".into(),
        ground_truth: Some(gt.to_path_buf()),
        progress: false,
        ..Default::default()
    }
}

fn copy_ws(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for f in ["database.db", "manifest.json", "frames.json", "image_list.txt"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
}

fn stage_s(r: &ReconstructReport, name: &str) -> f64 {
    r.stages.iter().filter(|s| s.name == name).map(|s| s.wall_s).sum()
}

/// Later visits of a room that share a sub-model with an earlier visit of it.
fn joined_revisits(ws: &Path, meta: &serde_json::Value) -> usize {
    let part_rooms: Vec<u64> = meta["part_rooms"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
    let models = read_sparse(&ws.join("sparse")).unwrap_or_default();
    let mut joined = BTreeSet::new();
    for (_, m) in &models {
        let parts: BTreeSet<u64> = m
            .images
            .values()
            .filter_map(|im| meta["frame_part"][frame_index_from_name(&im.name).unwrap()].as_u64())
            .collect();
        for &p in &parts {
            if parts.iter().any(|&q| q < p && part_rooms[q as usize] == part_rooms[p as usize]) {
                joined.insert(p);
            }
        }
    }
    joined.len()
}

/// QwP and Succ of the VQ3D rows on a workspace's sub-models.
fn vq3d(clip: &Path, ws: &Path) -> (f64, f64) {
    let out = ws.join("vq3d");
    let ok = |args: &[&Path]| {
        let o = Command::new(bin()).args(args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let p = |s: &str| PathBuf::from(s);
    ok(&[
        &p("register"),
        &p("--model"),
        &ws.join("sparse"),
        &p("--reference"),
        &clip.join("baseline"),
        &p("--frames"),
        &ws.join("frames.json"),
        &p("--out"),
        &out.join("register"),
    ]);
    ok(&[
        &p("localize"),
        &p("--annotations"),
        &clip.join("annotations.json"),
        &p("--tracks"),
        &clip.join("tracks.json"),
        &p("--poses"),
        &out.join("register/poses.json"),
        &p("--depth"),
        &clip.join("depth"),
        &p("--intrinsics"),
        &clip.join("intrinsics.json"),
        &p("--out"),
        &out.join("predictions.json"),
    ]);
    let e = ok(&[
        &p("evaluate"),
        &p("--results"),
        &out.join("predictions.json"),
        &p("--convention"),
        &p("egoloc"),
        &p("--json"),
    ]);
    let v: serde_json::Value = serde_json::from_str(&e).unwrap();
    let v = v.get("scores").cloned().unwrap_or(v);
    (v["qwp"].as_f64().unwrap_or(f64::NAN), v["succ"].as_f64().unwrap_or(f64::NAN))
}

fn row(name: &str, r: &ReconstructReport, ws: &Path, clip: &Path, meta: &serde_json::Value, seconds: &str) {
    let m = r.model.clone().unwrap_or_default();
    let gt = r.ground_truth.as_ref();
    let (qwp, succ) = vq3d(clip, ws);
    println!(
        "| {name} | {seconds} | {} | {:.1}% | {:.3}% | {} | {qwp:.1}% | {succ:.1}% |",
        m.sub_models.len(),
        100.0 * m.fraction_posed,
        100.0 * gt.and_then(|g| g.centre_rmse_fraction_of_path).unwrap_or(f64::NAN),
        joined_revisits(ws, meta)
    );
}

#[tokio::main]
async fn main() {
    if Command::new("colmap").arg("-h").output().is_err() {
        eprintln!("SKIP: colmap not found");
        return;
    }
    let parts = std::env::var("VQ3D_BENCH_PARTS").unwrap_or_else(|_| "hard,revisits".into());
    let keep = std::env::var_os("VQ3D_BENCH_KEEP").map(PathBuf::from);
    let tmp = tempfile::tempdir().unwrap();
    let root = keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());

    if parts.contains("hard") {
        let frames = env_usize("VQ3D_BENCH_HARD_FRAMES", 300);
        let clip = root.join(format!("hard{frames}"));
        generate(&hard(frames, 11, 0, false), &clip).expect("synth");
        let (r, wall) =
            run(base_opts(&clip.join("images"), &root.join("hard-egoloc"), &clip.join("gt/sparse/0"))).await;
        let m = r.model.clone().unwrap_or_default();
        let sizes: Vec<usize> = m.sub_models.iter().map(|s| s.registered).collect();
        println!(
            "synth --preset hard, {frames} frames 320x240 seed 11, egoloc: {:.1}% registered ({} of {frames}) in {} sub-models {:?}, centre RMSE {:.3}% of the path; {wall:.0} s ({})",
            100.0 * m.fraction_posed,
            m.registered_total,
            m.sub_models.len(),
            sizes,
            100.0 * r.ground_truth.as_ref().and_then(|g| g.centre_rmse_fraction_of_path).unwrap_or(f64::NAN),
            r.colmap_version
        );
    }

    if parts.contains("revisits") {
        let frames = env_usize("VQ3D_BENCH_FRAMES", 480);
        let clip = root.join(format!("revisits{frames}"));
        let synth = hard(frames, 12, 4, true);
        generate(&synth, &clip).expect("synth");
        let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
        let images = clip.join("images");
        let gt = clip.join("gt/sparse/0");
        println!(
            "clip: {frames} frames 320x240 seed 12, --revisits --breaks 4 (rooms {}), --preset hard, egoloc",
            meta["part_rooms"]
        );
        println!("| run | seconds | sub-models | registered | RMSE / path | revisits joined | QwP | Succ |");
        println!("|---|---|---|---|---|---|---|---|");

        let ws_seq = root.join("seq");
        let (seq, _) = run(base_opts(&images, &ws_seq, &gt)).await;
        let t_seq = stage_s(&seq, "matcher");
        row("sequential", &seq, &ws_seq, &clip, &meta, &format!("matching {t_seq:.1}"));

        let ws_lp = root.join("loop-pairs");
        copy_ws(&ws_seq, &ws_lp);
        let (lp, _) = run(ReconstructOptions { loop_pairs: Some(3), ..base_opts(&images, &ws_lp, &gt) }).await;
        let t_lp = stage_s(&lp, "loop_pairs");
        let info = lp.loop_pairs.clone().unwrap_or_default();
        row(
            "sequential + --loop-pairs 3",
            &lp,
            &ws_lp,
            &clip,
            &meta,
            &format!(
                "matching {t_seq:.1} + loop stage {t_lp:.1} ({:.0}% of matching; finder {:.1}; {} candidates, {} verified)",
                100.0 * t_lp / t_seq,
                info.finder_s,
                info.candidates,
                info.verified
            ),
        );

        let tree = root.join("tree.bin");
        let t0 = Instant::now();
        let o = Command::new("colmap")
            .args(["vocab_tree_builder", "--database_path"])
            .arg(ws_seq.join("database.db"))
            .arg("--vocab_tree_path")
            .arg(&tree)
            .args(["--num_visual_words", "4096"])
            .output()
            .unwrap();
        assert!(o.status.success(), "vocab_tree_builder: {}", String::from_utf8_lossy(&o.stderr));
        let t_tree = t0.elapsed().as_secs_f64();
        let ws_vt = root.join("vocab-tree");
        copy_ws(&ws_seq, &ws_vt);
        let (vt, _) =
            run(ReconstructOptions { vocab_tree: Some(tree.clone()), ..base_opts(&images, &ws_vt, &gt) }).await;
        row(
            "sequential + loop detection, built tree",
            &vt,
            &ws_vt,
            &clip,
            &meta,
            &format!("tree build {t_tree:.1} + matching {:.1}", stage_s(&vt, "matcher")),
        );
        let mut counts = BTreeMap::new();
        for (name, ws) in [("sequential", &ws_seq), ("loop-pairs", &ws_lp), ("vocab-tree", &ws_vt)] {
            counts.insert(name, joined_revisits(ws, &meta));
        }
        println!("revisits joined: {counts:?}");
    }
    if let Some(k) = keep {
        println!("workspaces kept in {}", k.display());
    }
}
