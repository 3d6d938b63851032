//! Per-scan intrinsics into COLMAP (real COLMAP 3.8): the options `FixedCamera` gives —
//! what `reconstruct --intrinsics FILE --scan UID` passes — make the mapper's model carry
//! exactly those parameters (bit for bit) in `cameras.bin`, with the resolution read from the
//! frames.

mod common;

use std::process::Command;

use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::read_sparse;
use vq3d_colmap::ego4d::intrinsics::{FisheyeIntrinsics, ScanIntrinsicsFile, fixed_camera_for_images};

#[test]
fn fixed_scan_intrinsics_reach_cameras_bin_unchanged() {
    if !common::require_colmap("fixed_scan_intrinsics_reach_cameras_bin_unchanged") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let clip = common::cached("ego4d-fisheye-fixed-320", |d| {
        common::run_ok([
            "synth".as_ref(),
            "--out".as_ref(),
            d.join("clip").as_os_str(),
            "--frames".as_ref(),
            "8".as_ref(),
            "--width".as_ref(),
            "320".as_ref(),
            "--height".as_ref(),
            "240".as_ref(),
            "--camera-model".as_ref(),
            "RADIAL_FISHEYE".as_ref(),
            "--seed".as_ref(),
            "11".as_ref(),
            "--depth-format".as_ref(),
            "none".as_ref(),
        ]);
    })
    .join("clip");
    let images = clip.join("images");
    // A scan file whose 320×240 entry is deliberately not the truth (so that a refined camera
    // would drift from it) and with digits that a short float print would lose.
    let given = FisheyeIntrinsics { f: 161.234567890123, cx: 160.0, cy: 120.0, k1: 0.0612345678901, k2: 0.00187654321 };
    let mut file = ScanIntrinsicsFile::default();
    file.scans.entry("scan_a".into()).or_default().insert((320, 240), given);
    file.scans.entry("scan_a".into()).or_default().insert((1920, 1080), FisheyeIntrinsics { f: 1.0, ..given });
    let path = dir.path().join("scan_to_intrinsics.json");
    file.write(&path).unwrap();
    let cam = fixed_camera_for_images(&path, "scan_a", &images).unwrap();
    assert_eq!((cam.width, cam.height, cam.intrinsics), (320, 240, given));
    let e = fixed_camera_for_images(&path, "scan_b", &images).unwrap_err().to_string();
    assert!(e.contains("scan_b") && e.contains("scan_a"), "{e}");

    let db = dir.path().join("database.db");
    let sparse = dir.path().join("sparse");
    std::fs::create_dir_all(&sparse).unwrap();
    let flags =
        |opts: Vec<(String, String)>| opts.into_iter().flat_map(|(k, v)| [format!("--{k}"), v]).collect::<Vec<_>>();
    let run = |stage: &str, args: Vec<String>| {
        let out = Command::new("colmap").arg(stage).args(&args).output().unwrap();
        assert!(out.status.success(), "colmap {stage} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    let mut fe =
        vec!["--database_path".into(), db.display().to_string(), "--image_path".into(), images.display().to_string()];
    fe.extend([
        "--SiftExtraction.use_gpu".into(),
        "0".into(),
        "--SiftExtraction.max_num_features".into(),
        "1024".into(),
    ]);
    fe.extend(flags(cam.feature_extractor_options()));
    assert!(fe.contains(&"--ImageReader.camera_params".to_string()));
    run("feature_extractor", fe);
    run(
        "exhaustive_matcher",
        vec!["--database_path".into(), db.display().to_string(), "--SiftMatching.use_gpu".into(), "0".into()],
    );
    let mut mp =
        vec!["--database_path".into(), db.display().to_string(), "--image_path".into(), images.display().to_string()];
    mp.extend(["--output_path".into(), sparse.display().to_string()]);
    mp.extend(flags(cam.mapper_options()));
    assert!(mp.contains(&"--Mapper.ba_refine_focal_length".to_string()));
    run("mapper", mp);

    let models = read_sparse(&sparse).unwrap();
    assert!(!models.is_empty());
    for (name, rec) in &models {
        assert!(rec.images.len() >= 3, "model {name}: {} images", rec.images.len());
        assert_eq!(rec.cameras.len(), 1);
        let c = rec.cameras.values().next().unwrap();
        assert_eq!(c.model, CameraModel::RadialFisheye);
        assert_eq!((c.width, c.height), (320, 240));
        assert_eq!(c.params, given.colmap_params().to_vec(), "model {name}: parameters changed");
        println!("model {name}: {} images, camera {:?}", rec.images.len(), c.params);
    }
}

/// The tokens after `--name` in a recorded command line (COLMAP's `--Section.option value`).
fn option_value<'a>(command_line: &'a str, name: &str) -> Option<&'a str> {
    let toks: Vec<&str> = command_line.split_whitespace().collect();
    let flag = format!("--{name}");
    let hits: Vec<usize> = toks.iter().enumerate().filter(|(_, t)| **t == flag).map(|(i, _)| i).collect();
    assert!(hits.len() <= 1, "{name} given {} times in {command_line}", hits.len());
    hits.first().and_then(|&i| toks.get(i + 1).copied())
}

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// Checks the recorded command lines (report, manifest and each stage log's header) and the
/// model's `cameras.bin` of a `reconstruct --intrinsics … --scan …` workspace against `want`.
fn assert_fixed_camera_in_workspace(ws: &std::path::Path, want: &FisheyeIntrinsics) {
    let report = json(&ws.join("report.json"));
    assert_eq!(report["status"], "ok", "{report}");
    let manifest = json(&ws.join("manifest.json"));
    for stage in report["stages"].as_array().unwrap() {
        let name = stage["name"].as_str().unwrap();
        let line = stage["command_line"].as_str().unwrap();
        assert_eq!(manifest["stages"][name]["command_line"].as_str(), Some(line), "{name}: manifest differs");
        let log = std::fs::read_to_string(stage["log"].as_str().unwrap()).unwrap();
        assert!(log.lines().take(3).any(|l| l == format!("# {line}")), "{name}: log header differs from {line}");
        match name {
            "feature_extractor" => {
                assert_eq!(option_value(line, "ImageReader.camera_model"), Some("RADIAL_FISHEYE"), "{line}");
                assert_eq!(option_value(line, "ImageReader.single_camera"), Some("1"), "{line}");
                let params: Vec<f64> = option_value(line, "ImageReader.camera_params")
                    .unwrap_or_else(|| panic!("no camera_params in {line}"))
                    .split(',')
                    .map(|v| v.parse().unwrap())
                    .collect();
                assert_eq!(params, want.colmap_params().to_vec(), "{line}");
            }
            "mapper" => {
                for opt in ["ba_refine_focal_length", "ba_refine_principal_point", "ba_refine_extra_params"] {
                    assert_eq!(option_value(line, &format!("Mapper.{opt}")), Some("0"), "{opt} in {line}");
                }
            }
            _ => assert!(!line.contains("ImageReader.") && !line.contains("ba_refine"), "{line}"),
        }
    }
    let models = read_sparse(&ws.join("sparse")).unwrap();
    assert!(!models.is_empty());
    let mut registered = 0;
    for (name, rec) in &models {
        registered += rec.images.len();
        assert_eq!(rec.cameras.len(), 1, "model {name}");
        let c = rec.cameras.values().next().unwrap();
        assert_eq!(c.model, CameraModel::RadialFisheye, "model {name}");
        assert_eq!((c.width, c.height), (320, 240), "model {name}");
        assert_eq!(c.params.len(), 5);
        for (got, want) in c.params.iter().zip(want.colmap_params()) {
            assert!((got - want).abs() <= 1e-9, "model {name}: camera {:?} != {:?}", c.params, want);
        }
    }
    assert!(registered >= 30, "only {registered} frames registered");
    println!("{}: {} sub-model(s), {registered} frames, camera {:?}", ws.display(), models.len(), want);
}

/// `reconstruct --intrinsics FILE --scan UID` with real COLMAP on a synthetic RADIAL_FISHEYE
/// clip: the synth's own `intrinsics.json` (Ego4D layout) goes to COLMAP exactly and stays
/// fixed; a rerun reuses everything; a changed intrinsics file reruns every COLMAP stage and a
/// deliberately wrong camera also comes out unchanged (so it was not refined).
#[test]
fn reconstruct_with_scan_intrinsics_passes_and_keeps_exactly_those_parameters() {
    if !common::require_colmap("reconstruct_with_scan_intrinsics") {
        return;
    }
    let clip = common::synth_clip(
        "ego4d-fisheye-reconstruct-40",
        &[
            "--frames",
            "40",
            "--width",
            "320",
            "--height",
            "240",
            "--camera-model",
            "RADIAL_FISHEYE",
            "--seed",
            "7",
            "--depth-format",
            "none",
        ],
    );
    let scan = json(&clip.join("clip.json"))["scan_uid"].as_str().unwrap().to_string();
    let file = clip.join("intrinsics.json");
    let truth = ScanIntrinsicsFile::read(&file).unwrap().lookup(&scan, 320, 240).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    let run = |intrinsics: &std::path::Path| {
        let out = common::run_ok([
            "reconstruct".as_ref(),
            "--engine".as_ref(),
            "colmap".as_ref(),
            "--images".as_ref(),
            clip.join("images").as_os_str(),
            "--workspace".as_ref(),
            ws.as_os_str(),
            "--profile".as_ref(),
            "fast".as_ref(),
            "--intrinsics".as_ref(),
            intrinsics.as_os_str(),
            "--scan".as_ref(),
            scan.as_ref(),
            "--no-progress".as_ref(),
            "--json".as_ref(),
        ]);
        serde_json::from_str::<serde_json::Value>(&out).unwrap()
    };
    let r = run(&file);
    assert_eq!(r["fixed_camera"]["scan"], scan.as_str());
    assert_eq!(r["fixed_camera"]["width"], 320);
    assert_fixed_camera_in_workspace(&ws, &truth);

    // Same inputs: nothing runs.
    let r = run(&file);
    assert!(r["stages"].as_array().unwrap().iter().all(|s| s["reused"] == true), "{r}");

    // Other intrinsics (same scan and resolution): every COLMAP stage reruns, and the camera
    // is exactly the given one although it is not the truth.
    let off = FisheyeIntrinsics { f: truth.f * 1.03, k1: truth.k1 + 0.01, ..truth };
    let mut other = ScanIntrinsicsFile::default();
    other.scans.entry(scan.clone()).or_default().insert((320, 240), off);
    let other_path = dir.path().join("scan_to_intrinsics.json");
    other.write(&other_path).unwrap();
    let r = run(&other_path);
    let ran: Vec<&str> = r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["reused"] == false)
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(ran, ["feature_extractor", "matcher", "mapper"], "{r}");
    assert_fixed_camera_in_workspace(&ws, &off);
}

/// A scan or resolution the file does not have, and conflicting camera flags, stop
/// `reconstruct` before it runs anything of COLMAP (here COLMAP is not even found: the
/// intrinsics error must come first), naming the file, the scan and what the file has.
#[test]
fn missing_scan_or_resolution_fails_before_any_colmap_command() {
    let Some(fx) = common::fixtures("missing_scan_or_resolution") else { return };
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    for i in 0..3 {
        image::RgbImage::new(320, 240).save(images.join(format!("frame_{i:06}.jpg"))).unwrap();
    }
    let ws = dir.path().join("ws");
    let fail = |extra: &[&str]| -> String {
        let mut args: Vec<std::ffi::OsString> = vec![
            "reconstruct".into(),
            "--engine".into(),
            "colmap".into(),
            "--images".into(),
            images.clone().into(),
            "--workspace".into(),
            ws.clone().into(),
            "--colmap".into(),
            "/nonexistent/colmap".into(),
            "--no-progress".into(),
        ];
        args.extend(extra.iter().map(std::ffi::OsString::from));
        let out = common::run_bin(&args);
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(!out.status.success(), "{extra:?} succeeded");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!err.contains("/nonexistent/colmap"), "{extra:?}: got to COLMAP: {err}");
        assert!(!ws.join("database.db").exists() && !ws.join("logs").exists());
        err
    };
    for name in ["ego4d", "egoloc"] {
        let file = fx.join(format!("ego4d/scan_to_intrinsics_{name}.json"));
        let f = file.to_str().unwrap();
        let e = fail(&["--intrinsics", f, "--scan", "no_such_scan"]);
        assert!(e.contains(f) && e.contains("no_such_scan") && e.contains("unict_Baker_32"), "{e}");
        // The scan exists, at 1440×1080 and 1920×1080, not at the frames' 320×240.
        let e = fail(&["--intrinsics", f, "--scan", "unict_Scooter mechanic_31"]);
        assert!(
            e.contains(f)
                && e.contains("unict_Scooter mechanic_31")
                && e.contains("320x240")
                && e.contains("1440x1080")
                && e.contains("1920x1080"),
            "{e}"
        );
    }
    let file = fx.join("ego4d/scan_to_intrinsics_ego4d.json");
    let f = file.to_str().unwrap();
    let e = fail(&["--intrinsics", f]);
    assert!(e.contains("--scan"), "{e}");
    let e = fail(&["--intrinsics", f, "--scan", "unict_Baker_32", "--camera-params", "1,2,3,4,5"]);
    assert!(e.contains("--camera-params") && e.contains("--intrinsics"), "{e}");
    let e = fail(&["--intrinsics", f, "--scan", "unict_Baker_32", "--camera-model", "PINHOLE"]);
    assert!(e.contains("PINHOLE") && e.contains("RADIAL_FISHEYE"), "{e}");
    let e = fail(&[
        "--intrinsics",
        f,
        "--scan",
        "unict_Baker_32",
        "--colmap-option",
        "mapper:Mapper.ba_refine_focal_length=1",
    ]);
    assert!(e.contains("Mapper.ba_refine_focal_length"), "{e}");
    let e = fail(&["--intrinsics", "/nonexistent/scan_to_intrinsics.json", "--scan", "unict_Baker_32"]);
    assert!(e.contains("/nonexistent/scan_to_intrinsics.json"), "{e}");
}
