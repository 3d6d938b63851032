//! Per-scan intrinsics into COLMAP (real COLMAP 3.8): the options `FixedCamera` gives —
//! what `reconstruct --intrinsics FILE --scan UID` passes — make the mapper's model carry
//! exactly those parameters (bit for bit) in `cameras.bin`, with the resolution read from the
//! frames.

mod common;

use std::process::Command;

use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::read_sparse;
use vq3d_colmap::pipeline::ego4d_intrinsics::{FisheyeIntrinsics, ScanIntrinsicsFile, fixed_camera_for_images};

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
