//! `--profile long` is one algorithm on both engines, and `--engine auto` (the default) picks
//! the engine, with the real COLMAP 3.8 binary and the real pycolmap 4.2.1:
//! - with no `--engine`, a run takes pycolmap where its interpreter imports it and says why in
//!   `report.json`; with `--pycolmap-python` naming an interpreter without pycolmap it takes the
//!   binary, with the reason, and no error;
//! - both runs of `long` (keyframe windows, leftover registration, final adjustment) plan the
//!   same windows over the same frames and report the same steps: windows, merge, leftovers
//!   registered by PnP and triangulated (≥ 90% of the ≥ 10 offered), one final adjustment per
//!   merged model; both register ≥ 95% of the clip with a centre RMSE ≤ 0.5% of the path.
//!
//! Skipped without COLMAP or pycolmap unless `VQ3D_REQUIRE_COLMAP=1`.

mod common;

use std::path::Path;

use serde_json::Value;

fn report(ws: &Path) -> Value {
    let p = ws.join("report.json");
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// `reconstruct --profile long` over the canonical 60-frame clip in windows of 14 keyframes
/// (28 frames) sharing 5, so that the clip has several windows and leftovers.
fn long_run(ws: &Path, extra: &[&str]) -> (Value, String) {
    let clip = common::clip60();
    let images = clip.join("images").display().to_string();
    let gt = clip.join("gt/poses.json").display().to_string();
    let ws_s = ws.display().to_string();
    let mut a: Vec<&str> = vec!["reconstruct", "--images", &images, "--workspace", &ws_s, "--profile", "long"];
    a.extend(["--chunk-frames", "14", "--chunk-overlap", "5", "--ground-truth", &gt, "--no-progress"]);
    a.extend(extra);
    let out = common::run_bin(&a);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{a:?}:\n{stderr}");
    (report(ws), stderr)
}

/// The steps a chunked report lists, for comparison across engines.
fn steps(r: &Value) -> (Value, Vec<(u64, u64, u64)>, usize) {
    let c = &r["chunked"];
    let windows = c["windows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| (w["start"].as_u64().unwrap(), w["end"].as_u64().unwrap(), w["frames"].as_u64().unwrap()))
        .collect();
    (c["options"].clone(), windows, c["merge"]["pieces"].as_u64().unwrap_or(0) as usize)
}

fn check_long(r: &Value, engine: &str) {
    let c = &r["chunked"];
    assert_eq!(c["options"]["stride"], 2, "{engine}: keyframe windows");
    let leftovers = c["leftovers"].as_array().unwrap();
    assert!(!leftovers.is_empty(), "{engine}: no leftover step in {c:#}");
    // How many frames are left over depends on the draw: a window remapped over every frame
    // (`remap`) leaves none in its range. So the step must have had work and done nearly all of it.
    let registered: u64 = leftovers.iter().map(|l| l["registered"].as_u64().unwrap()).sum();
    let offered: u64 = leftovers.iter().map(|l| l["candidates"].as_u64().unwrap()).sum();
    assert!(offered >= 10, "{engine}: only {offered} leftover candidates: {leftovers:#?}");
    assert!(
        registered * 10 >= offered * 9,
        "{engine}: {registered} of {offered} leftover frames registered: {leftovers:#?}"
    );
    assert!(leftovers.iter().all(|l| l["error"].is_null()), "{engine}: a leftover command failed: {leftovers:#?}");
    let models = r["model"]["sub_models"].as_array().map_or(0, Vec::len);
    assert_eq!(c["final_ba"].as_array().unwrap().len(), models, "{engine}: one final adjustment per merged model");
    let frac = r["model"]["fraction_posed"].as_f64().unwrap();
    assert!(frac >= 0.95, "{engine}: registered fraction {frac}");
    let rmse = r["ground_truth"]["centre_rmse_fraction_of_path"].as_f64().unwrap();
    assert!(rmse <= 0.005, "{engine}: centre RMSE {:.3}% of the path", rmse * 100.0);
}

#[test]
fn long_is_one_algorithm_on_both_engines_and_auto_picks_the_engine() {
    if !common::require_colmap("long_on_both_engines") {
        return;
    }
    let Some(py) = common::require_pycolmap("long_on_both_engines") else { return };
    let tmp = tempfile::tempdir().unwrap();
    // No --engine: pycolmap, where it imports.
    let py_s = py.display().to_string();
    let (rp, log_p) = long_run(&tmp.path().join("auto-pycolmap"), &["--pycolmap-python", &py_s]);
    assert_eq!(rp["engine"], "pycolmap", "{}", rp["engine_reason"]);
    let why = rp["engine_reason"].as_str().unwrap();
    assert!(why.starts_with("auto: pycolmap 4.") && why.contains(&py_s), "{why}");
    assert!(log_p.contains("engine: pycolmap (auto: pycolmap 4."), "no engine line in the log:\n{log_p}");
    // An interpreter without pycolmap: the binary, said so, and no error.
    let bare = "/usr/bin/python3";
    let (rc, log_c) = long_run(&tmp.path().join("auto-colmap"), &["--pycolmap-python", bare]);
    assert_eq!(rc["engine"], "colmap", "{}", rc["engine_reason"]);
    let why = rc["engine_reason"].as_str().unwrap();
    assert!(why.starts_with("auto: the colmap binary, because /usr/bin/python3") && why.contains("pycolmap"), "{why}");
    assert!(log_c.contains("engine: colmap (auto: the colmap binary"), "no engine line in the log:\n{log_c}");
    assert!(rc["colmap_version"].as_str().unwrap().starts_with("COLMAP 3."), "{}", rc["colmap_version"]);

    let (sp, sc) = (steps(&rp), steps(&rc));
    assert_eq!(sp.0, sc.0, "the engines planned different chunking");
    assert_eq!(sp.1, sc.1, "the engines cut different windows");
    assert!(sp.1.len() >= 3, "only {} windows: no test of merging", sp.1.len());
    for (r, e) in [(&rp, "pycolmap"), (&rc, "colmap")] {
        check_long(r, e);
        eprintln!(
            "{e}: {} of 60 registered in {} model(s), centre RMSE {:.3}% of the path, {} pieces merged, mapper {:.1} s",
            r["model"]["registered_total"],
            r["model"]["sub_models"].as_array().map_or(0, Vec::len),
            r["ground_truth"]["centre_rmse_fraction_of_path"].as_f64().unwrap() * 100.0,
            r["chunked"]["merge"]["pieces"],
            r["chunked"]["wall_s"].as_f64().unwrap_or(0.0)
        );
    }
    // The pycolmap run's leftovers went through the driver's PnP and triangulation stages.
    let logs = tmp.path().join("auto-pycolmap/logs");
    let names: Vec<String> =
        std::fs::read_dir(&logs).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert!(names.iter().any(|n| n.contains("_register.log")), "{names:?}");
    assert!(names.iter().any(|n| n.contains("_triangulate.log")), "{names:?}");
    let reg = names.iter().find(|n| n.contains("_register.log")).unwrap();
    let text = std::fs::read_to_string(logs.join(reg)).unwrap();
    assert!(text.contains("vq3d-pycolmap: pycolmap 4.2.1, stage register"), "{text}");
}
