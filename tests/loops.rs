//! Loop-closure pairs against real COLMAP 3.8 on a `synth --revisits` clip (rooms A → B → A,
//! a bare-surface break between visits): `reconstruct --profile fast` alone gives one sub-model
//! per visit (3); the same workspace rerun with `--loop-pairs 3` reuses extraction and
//! sequential matching, finds candidates natively, has COLMAP match and verify exactly those
//! (`matches_importer --match_type pairs`) and maps again: the two visits of room A become one
//! sub-model, no frame is lost, the centres stay within 0.5% of the path of the truth, and
//! COLMAP verified every candidate. Then the VQ3D rows (`register` → `localize` → `evaluate`)
//! with the clip's sparse baseline: QwP with loop pairs is at least QwP without, and higher on
//! this clip (the second visit of A has too few baseline frames to register on its own).
//! The same join on pycolmap 4.2.1 (`match_image_pairs` in place of `matches_importer`):
//! [`loop_pairs_join_the_visits_on_pycolmap`].

mod common;

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde_json::Value;
use vq3d_colmap::colmap::model::{Reconstruction, read_sparse};
use vq3d_colmap::poses::{PoseTable, frame_index_from_name};

/// 120 frames, two breaks, the walk returns to room A; a sparse baseline (10% of the frames)
/// that leaves the second visit of A with too few good poses to register alone.
const CLIP_ARGS: &[&str] = &[
    "--frames",
    "120",
    "--width",
    "320",
    "--height",
    "240",
    "--seed",
    "3",
    "--breaks",
    "2",
    "--revisits",
    "--queries",
    "4",
    "--baseline-coverage",
    "0.1",
];

fn clip() -> PathBuf {
    common::synth_clip("revisits120", CLIP_ARGS)
}

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// Exact matching and one thread: the same database and models on every run (COLMAP 3.8's
/// own matcher gave a new draw per clean build, and one draw in CI failed this test).
const REPRODUCIBLE: &[&str] = &["--exact-matching", "--threads", "1"];

/// The `fast` reconstruction without loop pairs.
fn baseline_ws(clip: &Path) -> PathBuf {
    common::reconstructed(
        "revisits120-fast-exact",
        &clip.join("images"),
        &[&["--profile", "fast"], REPRODUCIBLE].concat(),
    )
}

/// A workspace's database and manifest copied into `dir`, so that a run there reuses its
/// extraction and matching.
fn copy_features_and_matches(base: &Path, dir: &Path) {
    for f in ["database.db", "manifest.json", "frames.json", "image_list.txt"] {
        std::fs::copy(base.join(f), dir.join(f)).unwrap();
    }
}

/// The same workspace, copied, rerun with `--loop-pairs 3`: extraction and matching are reused
/// from the copy, so only the loop stage and the mapper run.
fn loops_ws(clip: &Path) -> PathBuf {
    let base = baseline_ws(clip);
    common::cached("revisits120-fast-exact-loops3", |dir| {
        copy_features_and_matches(&base, dir);
        common::run_ok([
            "reconstruct".as_ref(),
            "--engine".as_ref(),
            "colmap".as_ref(),
            "--images".as_ref(),
            clip.join("images").as_os_str(),
            "--workspace".as_ref(),
            dir.as_os_str(),
            "--profile".as_ref(),
            "fast".as_ref(),
            "--loop-pairs".as_ref(),
            "3".as_ref(),
            "--no-progress".as_ref(),
            REPRODUCIBLE[0].as_ref(),
            REPRODUCIBLE[1].as_ref(),
            REPRODUCIBLE[2].as_ref(),
        ]);
    })
}

/// Per sub-model: the clip parts (visits) of its frames.
fn parts_of(models: &[(String, Reconstruction)], meta: &Value) -> Vec<BTreeSet<u64>> {
    models
        .iter()
        .map(|(_, m)| {
            m.images
                .values()
                .filter_map(|im| meta["frame_part"][frame_index_from_name(&im.name).unwrap()].as_u64())
                .collect()
        })
        .collect()
}

/// Pooled centre RMSE after a similarity per sub-model (sub-models of ≥ 3 frames).
fn centre_rmse(models: &[(String, Reconstruction)], gt: &PoseTable) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (_, m) in models {
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for im in m.images.values() {
            let f = frame_index_from_name(&im.name).unwrap();
            src.push(im.cam_from_world.center());
            dst.push(gt.pose(f, true).unwrap().center());
        }
        if src.len() < 3 {
            continue;
        }
        let sim = vq3d_colmap::geometry::umeyama(&src, &dst, true).expect("alignment");
        sum += src.iter().zip(&dst).map(|(s, d)| (sim.transform_point(s) - d).norm_squared()).sum::<f64>();
        n += src.len();
    }
    (sum / n as f64).sqrt()
}

#[test]
fn loop_pairs_join_the_two_visits_of_a_room() {
    if !common::require_colmap("loop_pairs_join_the_two_visits_of_a_room") {
        return;
    }
    let clip = clip();
    let meta = read_json(&clip.join("clip.json"));
    assert_eq!(meta["part_rooms"], serde_json::json!([0, 1, 0]), "the clip walks A, B, A");
    let n = meta["frames"].as_u64().unwrap() as usize;
    let path_len = meta["path_length_m"].as_f64().unwrap();
    let gt = PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();

    let t0 = std::time::Instant::now();
    let base_ws = baseline_ws(&clip);
    let t_base = t0.elapsed().as_secs_f64();
    let base = read_sparse(&base_ws.join("sparse")).unwrap();
    let t1 = std::time::Instant::now();
    let ws = loops_ws(&clip);
    let t_loops = t1.elapsed().as_secs_f64();
    let with = read_sparse(&ws.join("sparse")).unwrap();

    let reg = |m: &[(String, Reconstruction)]| m.iter().map(|(_, r)| r.images.len()).sum::<usize>();
    let (base_parts, with_parts) = (parts_of(&base, &meta), parts_of(&with, &meta));
    let (rmse_base, rmse_with) = (centre_rmse(&base, &gt), centre_rmse(&with, &gt));
    let report = read_json(&ws.join("report.json"));
    let lp = &report["loop_pairs"];
    eprintln!(
        "without loop pairs: {} sub-models {:?}, {}/{n} registered, RMSE {:.4} m ({:.3}% of {:.2} m) [{t_base:.0} s]",
        base.len(),
        base_parts,
        reg(&base),
        rmse_base,
        100.0 * rmse_base / path_len,
        path_len
    );
    eprintln!(
        "with --loop-pairs 3: {} sub-models {:?}, {}/{n} registered, RMSE {:.4} m ({:.3}%); {} candidates, {} verified, {} inliers, finder {:.1} s [{t_loops:.0} s]",
        with.len(),
        with_parts,
        reg(&with),
        rmse_with,
        100.0 * rmse_with / path_len,
        lp["candidates"],
        lp["verified"],
        lp["inliers_total"],
        lp["finder_s"].as_f64().unwrap_or(f64::NAN)
    );

    // The premise: each visit alone.
    assert!(base.len() >= 3, "without loop pairs COLMAP made only {} sub-model(s)", base.len());
    assert!(base_parts.iter().all(|p| p.len() == 1), "a sub-model spans visits without loop pairs: {base_parts:?}");
    // Both visits of room A (parts 0 and 2) in one sub-model.
    assert!(
        with_parts.iter().any(|p| p.contains(&0) && p.contains(&2)),
        "the two visits of room A stay apart: {with_parts:?}"
    );
    assert!(with.len() < base.len(), "{} sub-models with loop pairs, {} without", with.len(), base.len());
    assert!(reg(&with) >= reg(&base), "registered {} with loop pairs < {} without", reg(&with), reg(&base));
    assert!(rmse_with <= 0.005 * path_len, "RMSE {rmse_with} m > 0.5% of the {path_len} m path");
    // Every candidate verified, and the report says what the database says.
    let cands = lp["candidates"].as_u64().unwrap();
    assert!(cands > 0, "no loop candidates: {lp}");
    assert_eq!(lp["verified"].as_u64(), Some(cands), "not every candidate verified: {lp}");
    let pairs = std::fs::read_to_string(ws.join("loop_pairs.txt")).unwrap();
    assert_eq!(pairs.lines().count() as u64, cands);
    let db = vq3d_colmap::colmap::database::Database::open(&ws.join("database.db")).unwrap();
    let ids = db.image_ids_by_name().unwrap();
    for (line, entry) in pairs.lines().zip(lp["pairs"].as_array().unwrap()) {
        let (a, b) = line.split_once(' ').unwrap();
        let g = db.two_view_geometry(ids[a], ids[b]).unwrap().unwrap_or_else(|| panic!("{line}: not verified"));
        assert_eq!(g.inliers.len() as u64, entry["inliers"].as_u64().unwrap(), "{line}");
        assert!(g.inliers.len() >= 15, "{line}: {} inliers", g.inliers.len());
    }
    let stages = common::stages_reused(&report);
    assert_eq!(
        stages,
        [("feature_extractor", true), ("matcher", true), ("loop_pairs", false), ("mapper", false)],
        "extraction and matching are reused, the loop stage and the mapper run"
    );
}

/// `register` → `localize` → `evaluate` on a workspace's sub-models; returns the scores.
fn vq3d_rows(clip: &Path, ws: &Path, out: &Path) -> Value {
    let s = |p: &Path| p.to_str().unwrap().to_string();
    common::run_ok([
        "register".to_string(),
        "--model".into(),
        s(&ws.join("sparse")),
        "--reference".into(),
        s(&clip.join("baseline")),
        "--frames".into(),
        s(&ws.join("frames.json")),
        "--out".into(),
        s(&out.join("register")),
    ]);
    common::run_ok([
        "localize".to_string(),
        "--annotations".into(),
        s(&clip.join("annotations.json")),
        "--tracks".into(),
        s(&clip.join("tracks.json")),
        "--poses".into(),
        s(&out.join("register/poses.json")),
        "--depth".into(),
        s(&clip.join("depth")),
        "--intrinsics".into(),
        s(&clip.join("intrinsics.json")),
        "--out".into(),
        s(&out.join("predictions.json")),
    ]);
    let e = common::run_ok([
        "evaluate".to_string(),
        "--results".into(),
        s(&out.join("predictions.json")),
        "--convention".into(),
        "egoloc".into(),
        "--json".into(),
    ]);
    let v: Value = serde_json::from_str(&e).unwrap();
    v.get("scores").cloned().unwrap_or(v)
}

#[test]
fn loop_pairs_raise_the_queries_with_a_pose() {
    if !common::require_colmap("loop_pairs_raise_the_queries_with_a_pose") {
        return;
    }
    let clip = clip();
    let meta = read_json(&clip.join("clip.json"));
    assert!(meta["cross_visit_queries"].as_u64().unwrap() >= 1, "no query asked on the way back: {}", meta["queries"]);
    let dir = tempfile::tempdir().unwrap();
    let without = vq3d_rows(&clip, &baseline_ws(&clip), &dir.path().join("without"));
    let with = vq3d_rows(&clip, &loops_ws(&clip), &dir.path().join("with"));
    let q = |v: &Value, k: &str| v[k].as_f64().unwrap();
    eprintln!(
        "VQ3D rows, {} queries: QwP {:.1}% / Succ {:.1}% without loop pairs, QwP {:.1}% / Succ {:.1}% with",
        q(&with, "total"),
        q(&without, "qwp"),
        q(&without, "succ"),
        q(&with, "qwp"),
        q(&with, "succ")
    );
    assert!(q(&with, "qwp") >= q(&without, "qwp"), "QwP fell with loop pairs: {without} → {with}");
    assert!(q(&with, "qwp") > q(&without, "qwp"), "QwP did not rise on this clip: {without} → {with}");
}

/// A `fast` run on pycolmap into a fresh copy of `base`'s extraction and matching (or from the
/// images when `base` is None), with `extra` arguments.
fn pycolmap_ws(key: &str, clip: &Path, base: Option<&Path>, extra: &[&str]) -> PathBuf {
    common::cached(key, |dir| {
        if let Some(base) = base {
            copy_features_and_matches(base, dir);
        }
        let mut args: Vec<std::ffi::OsString> = vec!["reconstruct".into(), "--engine".into(), "pycolmap".into()];
        args.extend(["--images".into(), clip.join("images").into_os_string()]);
        args.extend(["--workspace".into(), dir.as_os_str().to_owned(), "--no-progress".into()]);
        args.extend(["--profile", "fast"].iter().chain(extra).map(std::ffi::OsString::from));
        common::run_ok(args);
    })
}

#[test]
fn loop_pairs_join_the_visits_on_pycolmap() {
    if common::require_pycolmap("loop_pairs_join_the_visits_on_pycolmap").is_none() {
        return;
    }
    let clip = clip();
    let meta = read_json(&clip.join("clip.json"));
    let base_ws = pycolmap_ws("revisits120-pycolmap-fast", &clip, None, &[]);
    let ws = pycolmap_ws("revisits120-pycolmap-fast-loops3", &clip, Some(&base_ws), &["--loop-pairs", "3"]);
    let (base, with) = (read_sparse(&base_ws.join("sparse")).unwrap(), read_sparse(&ws.join("sparse")).unwrap());
    let (base_parts, with_parts) = (parts_of(&base, &meta), parts_of(&with, &meta));
    let report = read_json(&ws.join("report.json"));
    let lp = &report["loop_pairs"];
    let reg = |m: &[(String, Reconstruction)]| m.iter().map(|(_, r)| r.images.len()).sum::<usize>();
    eprintln!(
        "pycolmap: {base_parts:?} ({} registered) without loop pairs, {with_parts:?} ({}) with; {} candidates, {} verified",
        reg(&base),
        reg(&with),
        lp["candidates"],
        lp["verified"]
    );
    assert_eq!(report["engine"], "pycolmap", "{}", report["engine_reason"]);
    assert!(base_parts.iter().all(|p| p.len() == 1), "a sub-model spans visits without loop pairs: {base_parts:?}");
    assert!(
        with_parts.iter().any(|p| p.contains(&0) && p.contains(&2)),
        "the two visits of room A stay apart on pycolmap: {with_parts:?}"
    );
    assert!(reg(&with) >= reg(&base), "registered {} with loop pairs < {} without", reg(&with), reg(&base));
    let cands = lp["candidates"].as_u64().unwrap();
    assert!(cands > 0, "no loop candidates: {lp}");
    assert_eq!(lp["verified"].as_u64(), Some(cands), "not every candidate verified: {lp}");
    let stages = common::stages_reused(&report);
    assert_eq!(stages, [("feature_extractor", true), ("matcher", true), ("loop_pairs", false), ("mapper", false)]);
}
