//! `evaluate`: hand-computed cases for every metric (the Rz_90 turn, a query without an
//! estimate, the d_gt + δ threshold) and the published numbers of the real validation results
//! file under both conventions.

mod common;

use serde_json::{Value, json};
use vq3d_colmap::vq3d::annotations::AnnotationFile;
use vq3d_colmap::vq3d::metrics::{Convention, evaluate};

fn ann(c: [f64; 3], s: [f64; 3], r: [f64; 3]) -> Value {
    json!({"position": {"x": c[0], "y": c[1], "z": c[2]},
           "dimension": {"x": s[0], "y": s[1], "z": s[2]},
           "rotation": {"x": r[0], "y": r[1], "z": r[2]}})
}

fn file(qsets: Vec<Value>) -> AnnotationFile {
    let mut sets = serde_json::Map::new();
    for (i, q) in qsets.into_iter().enumerate() {
        sets.insert(format!("{}", i + 1), q);
    }
    let v = json!({"videos": [{"video_uid": "v", "clips": [{"clip_uid": "c",
        "annotations": [{}, {"query_sets": sets}]}]}]});
    AnnotationFile::parse(&v.to_string()).unwrap()
}

/// Box centre (3, 4, 0) in the annotation frame, i.e. (4, −3, 0) in the world frame; both
/// annotations agree (d_gt = 0) and have a diagonal of 0.5, so the threshold is 6·e^−0.5 ≈ 3.64.
fn three_queries() -> AnnotationFile {
    let b = ann([3.0, 4.0, 0.0], [0.3, 0.4, 0.0], [0.0, 0.0, 0.0]);
    let base = json!({"3d_annotation_1": b, "3d_annotation_2": b,
        "gt_3d_vec_world_1": [3.0, 4.0, 0.0], "mp_gt_3d_vec_world_1": [4.0, -3.0, 0.0],
        "gt_3d_vec_1": [0.0, 1.0, 0.0], "mp_gt_3d_vec_1": [1.0, 0.0, 0.0]});
    let with = |extra: Value| {
        let mut q = base.clone();
        q.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        q
    };
    file(vec![
        // A: predicted at the world-frame centre, with query-frame vectors.
        with(json!({"pred_3d_vec_world": [4.0, -3.0, 0.0], "mp_pred_3d_vec_world": [4.0, -3.0, 0.0],
            "pred_3d_vec": [1.0, 0.0, 0.0], "pred_3d_vec_query_frame": [0.0, 1.0, 0.0],
            "mp_pred_3d_vec_query_frame": [1.0, 1.0, 0.0]})),
        // B: predicted at the annotation-frame centre, no query-frame pose.
        with(json!({"pred_3d_vec_world": [3.0, 4.0, 0.0], "mp_pred_3d_vec_world": [3.0, 4.0, 0.0],
            "pred_3d_vec_query_frame": null})),
        // C: no estimate at all.
        base.clone(),
    ])
}

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-12)
}

#[test]
fn ego4d_convention_hand_computed() {
    let ev = evaluate(&three_queries(), Convention::Ego4d).unwrap();
    let s = &ev.scores;
    assert_eq!((s.total, s.with_estimate, s.with_query_pose), (3, 2, 1));
    // L2 against gt_3d_vec_world_1 = (3, 4, 0): A is √50 away, B is exact.
    assert!(close(s.l2, 50f64.sqrt() / 2.0), "{s:?}");
    // Success against Rz_90·c = (4, −3, 0): A succeeds, B (√50 ≈ 7.07 > 3.64) fails.
    assert_eq!(ev.queries.iter().map(|q| q.success).collect::<Vec<_>>(), vec![Some(true), Some(false), None]);
    assert!(close(s.succ_star, 50.0), "{s:?}");
    // Succ counts A (success with a query-frame vector) over all three queries.
    assert!(close(s.succ, 100.0 / 3.0), "{s:?}");
    assert!(close(s.qwp, 100.0 / 3.0), "{s:?}");
    // pred_3d_vec (1,0,0) against gt_3d_vec_1 (0,1,0).
    assert!(close(s.angle, std::f64::consts::FRAC_PI_2), "{s:?}");
}

#[test]
fn egoloc_convention_hand_computed() {
    let ev = evaluate(&three_queries(), Convention::Egoloc).unwrap();
    let s = &ev.scores;
    // B has pred_3d_vec_query_frame = null: no query-frame pose.
    assert_eq!((s.total, s.with_estimate, s.with_query_pose), (3, 2, 1));
    // mp keys: A is exact, B is √50 away from (4, −3, 0).
    assert!(close(s.l2, 50f64.sqrt() / 2.0), "{s:?}");
    assert_eq!(ev.queries.iter().map(|q| q.success).collect::<Vec<_>>(), vec![Some(true), Some(false), None]);
    assert!(close(s.succ_star, 50.0) && close(s.succ, 100.0 / 3.0) && close(s.qwp, 100.0 / 3.0), "{s:?}");
    // mp_pred_3d_vec_query_frame (1,1,0) against mp_gt_3d_vec_1 (1,0,0).
    assert!(close(s.angle, std::f64::consts::FRAC_PI_4), "{s:?}");
}

#[test]
fn threshold_uses_annotator_disagreement_and_box_size() {
    // Centres (0,0,0) and (0.3,0.4,0): d_gt = 0.5; zero-size boxes: δ = e^0 = 1; threshold 9.
    // c = Rz_90·(0.15, 0.2, 0) = (0.2, −0.15, 0).
    let b1 = ann([0.0, 0.0, 0.0], [0.0; 3], [0.0; 3]);
    let b2 = ann([0.3, 0.4, 0.0], [0.0; 3], [0.0; 3]);
    let q = |x: f64| {
        json!({"3d_annotation_1": b1, "3d_annotation_2": b2, "gt_3d_vec_world_1": [0.0, 0.0, 0.0],
               "pred_3d_vec_world": [0.2 + x, -0.15, 0.0]})
    };
    let ev = evaluate(&file(vec![q(8.99), q(9.01)]), Convention::Ego4d).unwrap();
    assert_eq!(ev.queries.iter().map(|q| q.success).collect::<Vec<_>>(), vec![Some(true), Some(false)]);
    // No query has a query-frame vector: the angle is numpy's mean of nothing (NaN → null).
    assert_eq!(ev.scores.angle, None);
    assert_eq!(ev.scores.succ, Some(0.0));
}

#[test]
fn egoloc_center_of_a_turned_box_is_the_turned_centre() {
    // A box turned 0.6 rad about z: the middle of its corners' bounds is still Rz_90·centre.
    let b = ann([1.0, -2.0, 0.5], [0.4, 0.2, 0.1], [0.0, 0.0, 0.6]);
    let q = json!({"3d_annotation_1": b, "3d_annotation_2": b, "mp_gt_3d_vec_world_1": [-2.0, -1.0, 0.5],
        "pred_3d_vec_world": [0.0, 0.0, 0.0], "mp_pred_3d_vec_world": [-2.0, -1.0, 0.5]});
    let f = file(vec![q]);
    let (_, qs) = f.queries().next().unwrap();
    let c = vq3d_colmap::vq3d::metrics::success_center(qs, Convention::Egoloc).unwrap();
    assert!((c - nalgebra::Vector3::new(-2.0, -1.0, 0.5)).norm() < 1e-12, "{c}");
    let ev = evaluate(&f, Convention::Egoloc).unwrap();
    assert_eq!(ev.scores.l2, Some(0.0));
    assert_eq!(ev.scores.succ_star, Some(100.0));
}

#[test]
fn malformed_results_name_the_query() {
    let f = file(vec![json!({"pred_3d_vec_world": [1.0, 2.0], "gt_3d_vec_world_1": [0.0, 0.0, 0.0]})]);
    let e = evaluate(&f, Convention::Ego4d).unwrap_err().to_string();
    assert!(e.contains("query set 1") && e.contains("pred_3d_vec_world"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.json");
    std::fs::write(&p, "{\"videos\": 3}").unwrap();
    let out = common::run_bin(["evaluate", "--results", p.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json") && err.contains("videos"), "{err}");
}

fn published(fx: &std::path::Path, convention: &str) -> Value {
    let r = fx.join("ego4d/baseline_val_last_val.json");
    let out = common::run_ok(["evaluate", "--results", r.to_str().unwrap(), "--convention", convention, "--json"]);
    serde_json::from_str(&out).unwrap()
}

fn near(v: &Value, key: &str, want: f64) {
    let got = v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"));
    assert!((got - want).abs() <= 1e-9, "{key}: {got} vs published {want}");
}

#[test]
fn fixture_scores_published_numbers_ego4d() {
    let Some(fx) = common::fixtures("fixture_scores_published_numbers_ego4d") else { return };
    let v = published(&fx, "ego4d");
    assert_eq!(
        (v["total"].as_u64(), v["with_estimate"].as_u64(), v["with_query_pose"].as_u64()),
        (Some(164), Some(152), Some(0))
    );
    near(&v, "l2", 2.045309343697277);
    near(&v, "succ_star", 62.5);
    near(&v, "succ", 0.0);
    near(&v, "qwp", 0.0);
    assert!(v["angle"].is_null(), "no pred_3d_vec: numpy's mean of nothing");
}

#[test]
fn fixture_scores_published_numbers_egoloc() {
    let Some(fx) = common::fixtures("fixture_scores_published_numbers_egoloc") else { return };
    let v = published(&fx, "egoloc");
    assert_eq!(
        (v["total"].as_u64(), v["with_estimate"].as_u64(), v["with_query_pose"].as_u64()),
        (Some(164), Some(152), Some(132))
    );
    near(&v, "l2", 2.0453093436972765);
    near(&v, "angle", 0.820526919030396);
    near(&v, "succ_star", 91.44736842105263);
    near(&v, "succ", 73.78048780487805);
    near(&v, "qwp", 80.48780487804879);
    assert!(v["table_row"].as_str().unwrap().contains("| 73.78 | 91.45 | 2.05 | 0.82 | 80.49 |"));
}

#[test]
fn fixture_per_clip_adds_up() {
    let Some(fx) = common::fixtures("fixture_per_clip_adds_up") else { return };
    let r = fx.join("ego4d/baseline_val_last_val.json");
    let out = common::run_ok([
        "evaluate",
        "--results",
        r.to_str().unwrap(),
        "--convention",
        "egoloc",
        "--json",
        "--per-clip",
    ]);
    let v: Value = serde_json::from_str(&out).unwrap();
    let clips = v["per_clip"].as_array().unwrap();
    let sum = |k: &str| clips.iter().map(|c| c[k].as_u64().unwrap()).sum::<u64>();
    assert_eq!((sum("total"), sum("with_estimate"), sum("with_query_pose")), (164, 152, 132));
    assert!(clips.iter().all(|c| c["clip_uid"].is_string()));
}
