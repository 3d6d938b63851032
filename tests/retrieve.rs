//! `reconstruct --retrieve K`, with the real pycolmap 4.2.1 (one thread) on the 140-frame
//! `synth --preset hard --fast-turns 4` clip: from the workspace without it, only the mapper
//! stage runs again; frames the mapper left in no sub-model (most of them inside fast head
//! turns) get poses, each close to the truth once registered to the world; no pose the mapper
//! found moves; `retrieval.json` and `report.json` say what the step did.
//!
//! Skipped without COLMAP or pycolmap unless `VQ3D_REQUIRE_COLMAP=1`.

mod common;

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use serde_json::Value;
use vq3d_colmap::colmap::model;
use vq3d_colmap::poses::PoseTable;

/// Every image of every sub-model: name → (sub-model, cam_from_world).
fn images(ws: &Path) -> BTreeMap<String, Vec<(String, vq3d_colmap::geometry::Rigid3)>> {
    let mut out: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for (k, m) in model::read_sparse(&ws.join("sparse")).unwrap() {
        for im in m.images.values() {
            out.entry(im.name.clone()).or_default().push((k.clone(), im.cam_from_world));
        }
    }
    out
}

fn register(clip: &Path, ws: &Path, out: &Path) -> PoseTable {
    let mut args: Vec<String> = ["register", "--model"].map(String::from).to_vec();
    args.extend([ws.join("sparse").display().to_string(), "--reference".into()]);
    args.extend([clip.join("baseline").display().to_string(), "--frames".into()]);
    args.extend([ws.join("frames.json").display().to_string(), "--out".into(), out.display().to_string()]);
    common::run_ok(args);
    PoseTable::read_any(&out.join("poses.json"), None).unwrap()
}

#[test]
fn retrieval_poses_frames_of_fast_turns_and_moves_no_pose() {
    if !common::require_colmap("retrieval_poses_frames_of_fast_turns_and_moves_no_pose") {
        return;
    }
    let Some(py) = common::require_pycolmap("retrieval_poses_frames_of_fast_turns_and_moves_no_pose") else {
        return;
    };
    let (clip, plain) = common::turns140_pycolmap(&py);
    let tmp = tempfile::tempdir().unwrap();
    let ws = tmp.path().join("ws");
    common::copy_dir(&plain, &ws);
    let mut args = common::turns140_reconstruct(&py, &clip, &ws);
    args.extend(["--retrieve".into(), "20".into()]);
    common::run_ok(args);

    let report: Value = serde_json::from_slice(&std::fs::read(ws.join("report.json")).unwrap()).unwrap();
    let ran = common::stages_reused(&report);
    assert_eq!(ran, [("feature_extractor", true), ("matcher", true), ("mapper", false)], "only the mapper reruns");
    let r = &report["retrieval"];
    let kept: Value = serde_json::from_slice(&std::fs::read(ws.join("retrieval.json")).unwrap()).unwrap();
    assert_eq!(&kept, r, "retrieval.json is report.json's retrieval");
    eprintln!(
        "turns140: {} of {} unposed frames registered; {} of {} pairs verified; {:.1} s",
        r["registered"],
        r["unposed"],
        r["verified"],
        r["candidates"],
        r["wall_s"].as_f64().unwrap()
    );

    // No pose of the mapper's moves; each of its images is in the same sub-model as before.
    let (before, after) = (images(&plain), images(&ws));
    for (name, poses) in &before {
        let now = after.get(name).unwrap_or_else(|| panic!("{name} lost its pose"));
        for (k, p) in poses {
            let q = now.iter().find(|(k2, _)| k2 == k).unwrap_or_else(|| panic!("{name} left sub-model {k}"));
            assert!(
                (p.rotation.angle_to(&q.1.rotation)) < 1e-9 && (p.translation - q.1.translation).norm() < 1e-9,
                "{name} moved in sub-model {k}"
            );
        }
    }
    let new: HashSet<&String> = after.keys().filter(|n| !before.contains_key(*n)).collect();
    assert_eq!(r["unposed"].as_u64().unwrap() as usize, 140 - before.len());
    assert_eq!(r["registered"].as_u64().unwrap() as usize, new.len());
    assert!(new.len() >= 3, "only {} frames registered: {r}", new.len());

    // In the world frame, every new frame is close to the truth, and most are turn frames.
    let clip_json: Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
    let turns: HashSet<usize> =
        clip_json["fast_turn_frames"].as_array().unwrap().iter().map(|f| f.as_u64().unwrap() as usize).collect();
    let posed = register(&clip, &ws, &tmp.path().join("reg"));
    let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None).unwrap();
    let frame = |name: &str| name.trim_start_matches("frame_").trim_end_matches(".jpg").parse::<usize>().unwrap();
    let mut in_turns = 0;
    for name in &new {
        let f = frame(name);
        let Some(p) = posed.pose(f, false) else { continue }; // its sub-model may stay unregistered
        let t = truth.pose(f, false).unwrap();
        let rot = vq3d_colmap::geometry::rotation_angle_deg(&(t.rotation * p.rotation.inverse()));
        let centre = (t.center() - p.center()).norm();
        eprintln!(
            "frame {f}{}: {rot:.2}°, {centre:.3} m off the truth",
            if turns.contains(&f) { " (turn)" } else { "" }
        );
        assert!(rot <= 5.0 && centre <= 0.3, "frame {f}: {rot:.2}°, {centre:.3} m off the truth");
        in_turns += usize::from(turns.contains(&f));
    }
    assert!(in_turns >= 2, "{in_turns} of the new frames are in fast turns");
}
