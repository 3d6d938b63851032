//! `localize` + `evaluate` on a clip from `vq3d-colmap synth` (rendered images, rendered depth,
//! response tracks from the rendered object pixels).
//!
//! With the true poses and the true (rendered) depth every query succeeds. The error is not
//! zero here: the median depth inside a box is the depth of the object's *visible surface* and
//! the box is the bounds of its visible pixels, so the answer lies on the object, within its
//! half-diagonal of the centre (tests/vq3d_localize.rs proves the 1 cm bound where the depth
//! is the centre's). With the simulated baseline poses, QwP is the fraction of queries whose
//! query frame and some usable track frame are posed, counted here from the files.

mod common;

use std::path::Path;

use serde_json::Value;

const ARGS: &[&str] = &[
    "--frames",
    "60",
    "--width",
    "320",
    "--height",
    "240",
    "--seed",
    // A seed whose baseline poses some query frames but not all (the test wants a partial QwP).
    "5",
    "--queries",
    "8",
    "--baseline-coverage",
    "0.5",
    "--supersample",
    "1",
];

fn clip() -> std::path::PathBuf {
    common::synth_clip("vq3d-q8-s5", ARGS)
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn localize(dir: &Path, poses: &str, out: &Path) -> Value {
    let s = common::run_ok([
        "localize",
        "--annotations",
        dir.join("annotations.json").to_str().unwrap(),
        "--tracks",
        dir.join("tracks.json").to_str().unwrap(),
        "--poses",
        dir.join(poses).to_str().unwrap(),
        "--depth",
        dir.join("depth").to_str().unwrap(),
        "--intrinsics",
        dir.join("intrinsics.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    serde_json::from_str(&s).unwrap()
}

fn evaluate(p: &Path, conv: &str) -> Value {
    serde_json::from_str(&common::run_ok([
        "evaluate",
        "--results",
        p.to_str().unwrap(),
        "--convention",
        conv,
        "--json",
    ]))
    .unwrap()
}

fn query_sets(v: &Value) -> Vec<&Value> {
    let mut out = Vec::new();
    for vid in v["videos"].as_array().unwrap() {
        for c in vid["clips"].as_array().unwrap() {
            for a in c["annotations"].as_array().unwrap() {
                if let Some(qs) = a["query_sets"].as_object() {
                    out.extend(qs.values());
                }
            }
        }
    }
    out
}

#[test]
fn synth_clip_true_poses_succeed() {
    let dir = clip();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pred.json");
    let summary = localize(&dir, "gt/poses.json", &out);
    assert_eq!(summary["answered"], 8, "{summary}");
    let e = evaluate(&out, "egoloc");
    println!("true poses, egoloc: {e}");
    assert_eq!(e["succ"].as_f64(), Some(100.0), "{e}");
    assert_eq!(e["succ_star"].as_f64(), Some(100.0), "{e}");
    assert_eq!(e["qwp"].as_f64(), Some(100.0), "{e}");
    let g = evaluate(&out, "ego4d");
    assert_eq!(g["l2"], e["l2"], "both conventions measure L2 on the same point");
    for q in query_sets(&json(&out)) {
        let p: Vec<f64> = serde_json::from_value(q["mp_pred_3d_vec_world"].clone()).unwrap();
        let c: Vec<f64> = serde_json::from_value(q["mp_gt_3d_vec_world_1"].clone()).unwrap();
        let d = &q["3d_annotation_1"]["dimension"];
        let half_diag = (["x", "y", "z"].iter().map(|k| d[k].as_f64().unwrap().powi(2)).sum::<f64>()).sqrt() / 2.0;
        let err = (0..3).map(|i| (p[i] - c[i]).powi(2)).sum::<f64>().sqrt();
        assert!(err <= half_diag, "error {err} m > half-diagonal {half_diag} m: {q}");
    }
}

#[test]
fn synth_clip_baseline_qwp_is_the_posed_fraction() {
    let dir = clip();
    // The baseline's validity, straight from the npy pair.
    let read = |name: &str| std::fs::read(dir.join("baseline").join(name)).unwrap();
    let good: Vec<bool> = npyz::NpyFile::new(&read("good_pose_reprojection.npy")[..]).unwrap().into_vec().unwrap();
    let mats: Vec<f64> = npyz::NpyFile::new(&read("cameras_pnp_triangulation.npy")[..]).unwrap().into_vec().unwrap();
    let posed = |f: i64| {
        f >= 0
            && (f as usize) < good.len()
            && good[f as usize]
            && mats[f as usize * 12..][..12].iter().any(|v| *v != 0.0)
    };
    let ann = json(&dir.join("annotations.json"));
    let tracks = json(&dir.join("tracks.json"));
    let uids: Vec<&str> = tracks["dataset_uids"].as_array().unwrap().iter().map(|u| u.as_str().unwrap()).collect();
    let (mut with_track, mut both, mut total) = (0, 0, 0);
    for q in query_sets(&ann) {
        total += 1;
        let i = uids.iter().position(|u| *u == q["dataset_uid"].as_str().unwrap()).unwrap();
        let boxes = tracks["predicted_response_track"][i][0]["bboxes"].as_array().unwrap();
        let usable = boxes.iter().any(|b| {
            let n = |k: &str| b[k].as_f64().unwrap();
            n("x1") < 319.0 && n("x2") > 1.0 && n("y1") < 239.0 && n("y2") > 1.0 && posed(b["fno"].as_i64().unwrap())
        });
        with_track += usable as usize;
        both += (usable && posed(q["query_frame"].as_i64().unwrap())) as usize;
    }
    assert_eq!(total, 8);
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pred.json");
    let summary = localize(&dir, "baseline", &out);
    assert_eq!(summary["answered"].as_u64(), Some(with_track as u64), "{summary}");
    for conv in ["egoloc", "ego4d"] {
        let e = evaluate(&out, conv);
        println!("baseline poses, {conv}: {e}");
        let want = both as f64 / total as f64 * 100.0;
        assert!((e["qwp"].as_f64().unwrap() - want).abs() < 1e-12, "{conv}: {e}, expected QwP {want}");
    }
    assert!(both > 0 && both < total, "the clip should give a partial QwP ({both}/{total})");
}
