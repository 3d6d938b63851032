//! `register --depth DIR`: a sub-model the similarity cannot register (here 3 common frames, one
//! of them 2 m off) placed by one common frame's reference pose and the scale its depth map
//! gives, with the real COLMAP 3.8 on the 100-frame hard clip (the workspace tests/synth_hard.rs
//! reconstructs), against the clip's truth; and a clear error for a depth folder that is not
//! there.

mod common;

use std::path::Path;

use serde_json::Value;
use vq3d_colmap::geometry::rotation_angle_deg;
use vq3d_colmap::poses::PoseTable;

fn register(clip: &Path, ws: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args: Vec<String> = ["register", "--model"].map(String::from).to_vec();
    for (k, v) in [
        ("", ws.join("sparse")),
        ("--reference", clip.join("baseline")),
        ("--frames", ws.join("frames.json")),
        ("--out", out.to_path_buf()),
    ] {
        if !k.is_empty() {
            args.push(k.into());
        }
        args.push(v.to_str().unwrap().into());
    }
    args.extend(["--num-frames", "100", "--json"].map(String::from));
    args.extend(extra.iter().map(|s| s.to_string()));
    common::run_bin(args)
}

#[test]
fn a_sub_model_with_too_few_agreeing_common_frames_is_anchored_on_depth() {
    if !common::require_colmap("a_sub_model_with_too_few_agreeing_common_frames_is_anchored_on_depth") {
        return;
    }
    let (clip, ws) = common::hard100();
    let tmp = tempfile::tempdir().unwrap();
    let (plain, anchored) = (tmp.path().join("plain"), tmp.path().join("anchored"));
    let depth = clip.join("depth");
    let out = register(&clip, &ws, &plain, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r_plain: Value = serde_json::from_slice(&out.stdout).unwrap();
    let out = register(&clip, &ws, &anchored, &["--depth", depth.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();

    let subs = |r: &Value| r["submodels"].as_array().unwrap().clone();
    let newly: Vec<(Value, Value)> = subs(&r_plain)
        .into_iter()
        .zip(subs(&r))
        .filter(|(a, b)| a["registered"] == false && b["registered"] == true)
        .collect();
    assert_eq!(newly.len(), 1, "one sub-model anchored: {}", r["submodels"]);
    let (before, after) = &newly[0];
    eprintln!("unregistered without --depth: {}; anchored: {}", before["reason"], after["depth_anchor"]);
    let anchor = &after["depth_anchor"];
    assert!(anchor["points"].as_u64().unwrap() >= vq3d_colmap::register::anchor::MIN_ANCHOR_POINTS as u64);
    assert!(anchor["log_spread"].as_f64().unwrap() <= vq3d_colmap::register::anchor::MAX_LOG_SPREAD);
    // Sub-models the similarity registered keep their transform.
    for (a, b) in subs(&r_plain).iter().zip(subs(&r)).filter(|(a, _)| a["registered"] == true) {
        assert_eq!(a["world_from_model"], b["world_from_model"]);
    }

    // The anchored sub-model's frames against the truth (the anchor frame's baseline pose has
    // 5 cm of noise per axis, synth's default).
    let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None).unwrap();
    let poses = PoseTable::read_any(&anchored.join("poses.json"), None).unwrap();
    let plain_poses = PoseTable::read_any(&plain.join("poses.json"), None).unwrap();
    let source = format!("submodel:{}", after["index"]);
    let (mut centre, mut rotation) = (Vec::new(), Vec::new());
    for f in 0..100 {
        let Some(p) = poses.get(f).filter(|p| p.source == source) else { continue };
        assert!(plain_poses.get(f).is_none(), "frame {f}: a pose the plain registration had changed source");
        let t = truth.pose(f, false).unwrap();
        centre.push((p.cam_from_world.center() - t.center()).norm());
        rotation.push(rotation_angle_deg(&(p.cam_from_world.rotation * t.rotation.inverse())));
    }
    centre.sort_by(f64::total_cmp);
    rotation.sort_by(f64::total_cmp);
    let med = |v: &[f64]| v[v.len() / 2];
    eprintln!(
        "{} frames newly posed: centre error median {:.3} m, max {:.3} m; rotation median {:.2}°, max {:.2}°",
        centre.len(),
        med(&centre),
        centre.last().unwrap(),
        med(&rotation),
        rotation.last().unwrap()
    );
    assert!(centre.len() >= 20, "{} frames", centre.len());
    assert!(med(&centre) < 0.15 && med(&rotation) < 2.0);
    assert_eq!(
        r["frames_posed"].as_u64().unwrap(),
        r_plain["frames_posed"].as_u64().unwrap() + centre.len() as u64,
        "the anchored frames are the only new ones"
    );
}

#[test]
fn a_missing_depth_folder_is_a_clear_error_and_writes_nothing() {
    if !common::require_colmap("a_missing_depth_folder_is_a_clear_error_and_writes_nothing") {
        return;
    }
    let (clip, ws) = common::hard100();
    let tmp = tempfile::tempdir().unwrap();
    let out_dir = tmp.path().join("out");
    let missing = tmp.path().join("no-such-depth");
    let out = register(&clip, &ws, &out_dir, &["--depth", missing.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("no-such-depth") && err.contains("depth"), "{err}");
    assert!(!out_dir.exists(), "outputs written on error");
}
