//! `vq3d-colmap reconstruct` against the real COLMAP: option validation and the
//! profile listing (the COLMAP runs are in `reconstruct_colmap.rs`).

mod common;

use std::time::{Duration, Instant};

#[test]
fn misspelled_option_fails_in_under_a_second_before_any_stage() {
    if !common::require_colmap("misspelled_option") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let images = tmp.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::write(images.join("frame_000000.jpg"), b"not decoded before validation").unwrap();
    let profile = tmp.path().join("published.toml");
    std::fs::write(
        &profile,
        "description = \"the published listing\"\n[mapper]\nMapper.ba_global_max_num_iterations = 30\nMapper.ba_global_max_refinement = 3\n",
    )
    .unwrap();
    let ws = tmp.path().join("ws");
    let t0 = Instant::now();
    let out = common::run_bin([
        "reconstruct".as_ref(),
        "--engine".as_ref(),
        "colmap".as_ref(),
        "--images".as_ref(),
        images.as_os_str(),
        "--workspace".as_ref(),
        ws.as_os_str(),
        "--profile".as_ref(),
        profile.as_os_str(),
    ]);
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("failed after {:.3} s: {err}", took.as_secs_f64());
    assert!(!out.status.success());
    assert!(err.contains("`--Mapper.ba_global_max_refinement`"), "{err}");
    assert!(err.contains("did you mean `--Mapper.ba_global_max_refinements`"), "{err}");
    assert!(took < Duration::from_secs(1), "took {took:?}");
    assert!(!ws.join("database.db").exists() && !ws.join(".staging").exists() && !ws.join("logs").exists());
}

#[test]
fn profiles_lists_every_builtin_with_a_purpose() {
    let out = common::run_ok(["profiles"]);
    for name in ["egoloc", "colmap-default", "exhaustive", "fast"] {
        let line = out.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("{name} missing:\n{out}"));
        assert!(line.len() > name.len() + 10, "{line}");
    }
    let ego = common::run_ok(["profiles", "egoloc"]);
    assert!(ego.contains("--Mapper.ba_global_max_refinements 3"), "{ego}");
}

/// `--ground-truth` is read before anything runs: a missing path or too few poses stop the run
/// naming it (COLMAP is not even looked for here).
#[test]
fn bad_ground_truth_fails_before_any_stage() {
    let tmp = tempfile::tempdir().unwrap();
    let images = tmp.path().join("images");
    std::fs::create_dir_all(&images).unwrap();
    std::fs::write(images.join("frame_000000.jpg"), b"not decoded before validation").unwrap();
    let few = tmp.path().join("poses.json");
    let mut t = vq3d_colmap::poses::PoseTable::with_len(2);
    for i in 0..2 {
        t.set(
            i,
            vq3d_colmap::poses::FramePose {
                cam_from_world: vq3d_colmap::geometry::Rigid3::identity(),
                good: true,
                source: "ground_truth".into(),
            },
        );
    }
    t.write_json(&few).unwrap();
    let ws = tmp.path().join("ws");
    for (gt, want) in [(tmp.path().join("nonexistent").join("poses.json"), "nonexistent"), (few.clone(), "at least 3")]
    {
        let out = common::run_bin([
            "reconstruct".as_ref(),
            "--engine".as_ref(),
            "colmap".as_ref(),
            "--images".as_ref(),
            images.as_os_str(),
            "--workspace".as_ref(),
            ws.as_os_str(),
            "--colmap".as_ref(),
            "/nonexistent/colmap".as_ref(),
            "--ground-truth".as_ref(),
            gt.as_os_str(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(err.contains("--ground-truth") && err.contains(want) && !err.contains("/nonexistent/colmap"), "{err}");
        assert!(!ws.exists());
    }
}
