//! `synth` against real COLMAP 3.8 (CPU, small SIFT, sequential matching): a 60-frame 320×240
//! clip registers in one model with camera centres within 1% of the path length after a
//! similarity alignment; a clip with `--breaks 2` splits into several sub-models, none of which
//! spans a break. COLMAP runs through `vq3d-colmap reconstruct --profile fast`.

mod common;

use std::path::{Path, PathBuf};

use vq3d_colmap::colmap::model::{Reconstruction, read_sparse};
use vq3d_colmap::poses::{PoseTable, frame_index_from_name};

/// The clip reconstructed by real COLMAP through `vq3d-colmap reconstruct --profile fast`
/// (1,536 SIFT features, sequential matching), in the cache the reconstruct tests share, so
/// that CI runs COLMAP once per clip.
fn reconstruct(key: &str, clip: &Path) -> (PathBuf, Vec<(String, Reconstruction)>) {
    let ws = common::reconstructed(&format!("{key}-fast"), &clip.join("images"), &["--profile", "fast"]);
    let models = read_sparse(&ws.join("sparse")).unwrap_or_default();
    (ws, models)
}

fn path_length(clip: &Path) -> f64 {
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
    meta["path_length_m"].as_f64().unwrap()
}

#[test]
fn clip60_registers_in_one_model_within_one_percent_of_the_path() {
    if !common::require_colmap("clip60_registers_in_one_model_within_one_percent_of_the_path") {
        return;
    }
    let clip = common::clip60();
    let (_ws, models) = reconstruct("clip60", &clip);
    assert!(!models.is_empty(), "COLMAP made no model");
    let (name, best) = models.iter().max_by_key(|(_, m)| m.images.len()).unwrap();
    let gt = PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let n = gt.len();
    let registered = best.images.len();
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for im in best.images.values() {
        let f = frame_index_from_name(&im.name).unwrap();
        src.push(im.cam_from_world.center());
        dst.push(gt.pose(f, true).unwrap().center());
    }
    let sim = vq3d_colmap::geometry::umeyama(&src, &dst, true).expect("alignment");
    let rmse = (src.iter().zip(&dst).map(|(s, d)| (sim.transform_point(s) - d).norm_squared()).sum::<f64>()
        / src.len() as f64)
        .sqrt();
    let len = path_length(&clip);
    eprintln!(
        "clip60: {} models; model {name}: {registered}/{n} registered ({:.1}%), RMSE {:.4} m = {:.3}% of the {len:.2} m path",
        models.len(),
        100.0 * registered as f64 / n as f64,
        rmse,
        100.0 * rmse / len
    );
    assert!(registered as f64 >= 0.95 * n as f64, "only {registered}/{n} frames in the largest model");
    assert!(rmse <= 0.01 * len, "camera-centre RMSE {rmse} m > 1% of the path length {len} m");
}

#[test]
fn breaks2_splits_into_sub_models_that_do_not_span_a_break() {
    if !common::require_colmap("breaks2_splits_into_sub_models_that_do_not_span_a_break") {
        return;
    }
    let clip = common::breaks2();
    let (_ws, models) = reconstruct("breaks2", &clip);
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
    let room = |f: usize| meta["frame_room"][f].as_u64();
    let sizes: Vec<usize> = models.iter().map(|(_, m)| m.images.len()).collect();
    eprintln!("breaks2: {} sub-models with {:?} images, breaks at {}", models.len(), sizes, meta["breaks"]);
    assert!(models.len() > 1, "COLMAP kept the clip with 2 breaks in {} model(s)", models.len());
    for (name, m) in &models {
        let rooms: std::collections::BTreeSet<Option<u64>> =
            m.images.values().map(|im| room(frame_index_from_name(&im.name).unwrap())).collect();
        assert_eq!(rooms.len(), 1, "sub-model {name} spans parts {rooms:?}");
    }
}
