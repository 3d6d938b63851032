//! The real Ego4D validation files parse and join: every VQ3D query set of `vq3d_val.json`
//! finds its VQ2D query (`vq_val_vq3d.json`) through the mapping file, and its `dataset_uid`
//! in `val_annot_vq3d.json`.

mod common;

use vq3d_colmap::vq3d::annotations::AnnotationFile;
use vq3d_colmap::vq3d::tracks::{Predictions, Vq2dJoin};

#[test]
fn real_validation_files_join() {
    let Some(fx) = common::fixtures("real_validation_files_join") else { return };
    let d = fx.join("ego4d");
    let vq3d = AnnotationFile::read(&d.join("vq3d_val.json")).unwrap();
    assert_eq!(vq3d.num_queries(), 164);
    let j = Vq2dJoin::build(
        &vq3d,
        &d.join("vq_val_vq3d.json"),
        Some(&d.join("val_annot_vq3d.json")),
        &d.join("mapping_vq2d_to_vq3d_queries_annotations_val.json"),
    )
    .unwrap();
    let r = &j.report;
    println!("{r:?}");
    assert_eq!(r.vq3d_queries, 164);
    assert_eq!(r.mapped, 164, "{r:?}");
    assert_eq!(r.found_vq2d_query, 164, "{r:?}");
    assert_eq!(r.valid_vq2d_query, 164, "{r:?}");
    assert_eq!(r.title_mismatches, 0, "{r:?}");
    assert_eq!(r.with_dataset_uid, 164, "{r:?}");
    // One VQ2D query has two annotation records (val_0000000149 and val_0000000154); the
    // authors' parser keeps the later one, and so do we.
    assert_eq!(r.ambiguous_dataset_uid, 1, "{r:?}");
    assert_eq!(r.vq2d_annotation_records, 228);
    assert!(r.unjoined.is_empty());
    let amb: Vec<_> = j.by_query.values().filter(|q| q.matches == 2).collect();
    assert_eq!(amb[0].dataset_uid.as_deref(), Some("val_0000000154"));
    // Every joined query has its query frame and ground-truth response track from VQ2D.
    assert!(j.by_query.values().all(|q| q.query_frame >= 0 && !q.gt_track.bboxes.is_empty()));
    // The results file with predictions parses as the same layout.
    let res = AnnotationFile::read(&d.join("baseline_val_last_val.json")).unwrap();
    assert_eq!(res.num_queries(), 164);
    // Ego4D's per-scan intrinsics read as RADIAL_FISHEYE cameras.
    let intr = vq3d_colmap::vq3d::intrinsics::Intrinsics::read(&d.join("scan_to_intrinsics_egoloc.json")).unwrap();
    let cam = intr.camera(Some("unict_Scooter mechanic_31"), Some((1920, 1080))).unwrap();
    assert_eq!(cam.model.name(), "RADIAL_FISHEYE");
    assert_eq!(cam.params, vec![1024.8266155770132, 960.0, 540.0, 0.30255376114399013, 0.22426695094136556]);
    let e = intr.camera(Some("unict_Scooter mechanic_31"), None).unwrap_err();
    assert!(e.contains("several resolutions"), "{e}");
}

#[test]
fn vq2d_predictions_layouts() {
    // Ego4D's layout (a list of candidate tracks per query) and the authors' extra wrapping.
    let plain = serde_json::json!({"dataset_uids": ["a", "b"], "predicted_response_track": [
        [{"bboxes": [{"fno": 3, "x1": 1, "x2": 5, "y1": 2, "y2": 6}], "score": 0.5}],
        [{"bboxes": [], "score": 0.1}]]});
    let p = Predictions::from_value(&plain).unwrap();
    assert_eq!(p.by_uid["a"].bboxes[0].fno, 3);
    assert_eq!(p.by_uid["a"].bboxes[0].center(), (3.0, 4.0));
    let wrapped = serde_json::json!({"predictions": {"dataset_uids": ["a", "b"], "predicted_response_track": [[
        {"bboxes": [{"fno": 3, "x1": 1, "x2": 5, "y1": 2, "y2": 6, "detection_score": 0.9}]},
        {"bboxes": []}]]}});
    let p = Predictions::from_value(&wrapped).unwrap();
    assert_eq!(p.by_uid["a"].bboxes[0].score, Some(0.9));
    assert!(p.by_uid["b"].bboxes.is_empty());
    let bad = serde_json::json!({"dataset_uids": ["a"], "predicted_response_track": [[{"bboxes": [{"fno": 1.5}]}]]});
    let e = Predictions::from_value(&bad).unwrap_err();
    assert!(e.contains("predicted_response_track[0] (a)") && e.contains("fno"), "{e}");
}
