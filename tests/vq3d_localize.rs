//! `localize` on a synthetic clip in Ego4D's layouts, built here from known geometry: a camera
//! turning on a circle in a room, query objects on a ring around it, exact depth maps (`.pfm`
//! in millimetres and half-size `.npy` in metres), exact response-track boxes. With the true
//! poses every query must succeed within 1 cm; with partial "baseline" poses QwP must equal the
//! fraction of queries whose query frame and some track frame are posed, counted here.

mod common;

use std::path::Path;

use nalgebra::{Matrix3, UnitQuaternion, Vector2, Vector3};
use serde_json::{Value, json};
use vq3d_colmap::colmap::camera_models::CameraModel;
use vq3d_colmap::colmap::model::{Camera, Image, Point2D, Point3D, Reconstruction};
use vq3d_colmap::geometry::Rigid3;
use vq3d_colmap::poses::{FramePose, PoseTable};
use vq3d_colmap::vq3d::annotations::AnnotationFile;
use vq3d_colmap::vq3d::depth::{DepthMap, DepthStore, pfm_bytes};
use vq3d_colmap::vq3d::localize::{ClipData, DepthSource, FrameChoice, Options, SfmIndex, localize_annotations};
use vq3d_colmap::vq3d::metrics::{Convention, evaluate};
use vq3d_colmap::vq3d::tracks::Predictions;

const N: usize = 120;
const W: u64 = 160;
const H: u64 = 120;
const CLIP: &str = "clip-synthetic-0001";

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Query {
    object: Vector3<f64>,
    track: Vec<(usize, [f64; 4])>,
    query_frame: usize,
}

struct Scene {
    camera: Camera,
    poses: Vec<Rigid3>,
    queries: Vec<Query>,
}

fn pose_at(i: usize) -> Rigid3 {
    let th = 2.0 * std::f64::consts::PI * i as f64 / N as f64;
    let c = Vector3::new(0.8 * th.cos(), 0.8 * th.sin(), 1.5);
    // Looking outward: rows right, down, forward (x right, y down, z forward).
    let f = Vector3::new(th.cos(), th.sin(), -0.1).normalize();
    let r = f.cross(&Vector3::z()).normalize();
    let d = f.cross(&r);
    let rot = Matrix3::from_rows(&[r.transpose(), d.transpose(), f.transpose()]);
    let q = UnitQuaternion::from_matrix(&rot);
    Rigid3::new(q, -(q * c))
}

fn scene(camera: Camera) -> Scene {
    let poses: Vec<Rigid3> = (0..N).map(pose_at).collect();
    let mut queries = Vec::new();
    for k in 0..12 {
        let phi = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / 12.0;
        let rad = 3.0 + 0.1 * (k % 3) as f64;
        let object = Vector3::new(rad * phi.cos(), rad * phi.sin(), 0.7 + 0.05 * (k % 4) as f64);
        let mut track = Vec::new();
        for (i, p) in poses.iter().enumerate() {
            let x = p.transform_point(&object);
            let Some(uv) = camera.project(&x) else { continue };
            let half = 0.5 * camera.focal().x * 0.25 / x.z;
            let b = [uv.x - half, uv.x + half, uv.y - half, uv.y + half];
            if b[0] > 2.0 && b[1] < W as f64 - 2.0 && b[2] > 2.0 && b[3] < H as f64 - 2.0 {
                track.push((i, b));
            }
            if track.len() == 8 {
                break;
            }
        }
        assert!(track.len() >= 4, "object {k} seen in {} frames", track.len());
        let query_frame = (track.last().unwrap().0 + 12).min(N - 1);
        queries.push(Query { object, track, query_frame });
    }
    Scene { camera, poses, queries }
}

fn world_to_annotation(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-v.y, v.x, v.z)
}

fn box_json(c: &Vector3<f64>) -> Value {
    json!({"position": {"x": c.x, "y": c.y, "z": c.z}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.3},
           "dimension": {"x": 0.25, "y": 0.25, "z": 0.25}})
}

fn v3(v: &Vector3<f64>) -> Value {
    json!([v.x, v.y, v.z])
}

/// Writes annotations, tracks, depth, intrinsics and poses (true and baseline) into `dir`.
fn write_clip(s: &Scene, dir: &Path, rng: &mut Lcg) -> PoseTable {
    let mut sets = serde_json::Map::new();
    let mut uids = Vec::new();
    let mut tracks = Vec::new();
    for (k, q) in s.queries.iter().enumerate() {
        let a1 = world_to_annotation(&q.object);
        let a2 = a1 + Vector3::new(0.02, -0.01, 0.0);
        let qp = &s.poses[q.query_frame];
        let uid = format!("val_{k:010}");
        let mut m = serde_json::Map::new();
        m.insert("object_title".into(), json!(format!("object {k}")));
        m.insert("query_frame".into(), json!(q.query_frame));
        m.insert("dataset_uid".into(), json!(uid));
        for (w, a) in [(1, a1), (2, a2)] {
            let world = Vector3::new(a.y, -a.x, a.z);
            m.insert(format!("3d_annotation_{w}"), box_json(&a));
            m.insert(format!("gt_3d_vec_world_{w}"), v3(&a));
            m.insert(format!("mp_gt_3d_vec_world_{w}"), v3(&world));
            m.insert(format!("gt_3d_vec_{w}"), v3(&qp.transform_point(&world)));
            m.insert(format!("mp_gt_3d_vec_{}", w - 1), v3(&qp.transform_point(&world)));
        }
        sets.insert(format!("{}", k + 1), Value::Object(m));
        uids.push(uid);
        let bboxes: Vec<Value> = q
            .track
            .iter()
            .map(|(f, b)| json!({"fno": f, "x1": b[0], "x2": b[1], "y1": b[2], "y2": b[3], "score": 0.5 + rng.next() / 2.0}))
            .collect();
        tracks.push(json!([{"bboxes": bboxes, "score": 1.0}]));
    }
    let ann = json!({"version": "1", "videos": [{"video_uid": "video-1", "scan_uid": "scan-1", "split": "val",
        "clips": [{"clip_uid": CLIP, "annotations": [{}, {"query_sets": sets, "annotation_uid": "ann-1"}]}]}]});
    std::fs::write(dir.join("annotations.json"), ann.to_string()).unwrap();
    let tr = json!({"version": "1.0", "dataset_uids": uids, "predicted_response_track": tracks});
    std::fs::write(dir.join("tracks.json"), tr.to_string()).unwrap();
    // Depth: background 6 m, a patch of the object's camera depth around each box.
    let depth = dir.join("depth");
    std::fs::create_dir_all(&depth).unwrap();
    let mut frames: Vec<usize> = s.queries.iter().flat_map(|q| q.track.iter().map(|t| t.0)).collect();
    frames.sort();
    frames.dedup();
    for f in frames {
        let mut m = DepthMap { width: W as usize, height: H as usize, data: vec![6.0; (W * H) as usize] };
        for q in &s.queries {
            for (tf, b) in &q.track {
                if *tf != f {
                    continue;
                }
                let z = s.poses[f].transform_point(&q.object).z as f32;
                for y in (b[2] - 6.0).max(0.0) as usize..((b[3] + 6.0) as usize).min(H as usize) {
                    for x in (b[0] - 6.0).max(0.0) as usize..((b[1] + 6.0) as usize).min(W as usize) {
                        m.data[y * W as usize + x] = z;
                    }
                }
            }
        }
        if f % 2 == 0 {
            let mm = DepthMap { data: m.data.iter().map(|v| v * 1000.0).collect(), ..m };
            std::fs::write(depth.join(format!("color_{f:07}.pfm")), pfm_bytes(&mm)).unwrap();
        } else {
            // Half size, metres: localize must resize it to the frame.
            let (w2, h2) = (W as usize / 2, H as usize / 2);
            let half: Vec<f32> = (0..h2)
                .flat_map(|y| (0..w2).map(move |x| (x, y)))
                .map(|(x, y)| m.data[(2 * y) * W as usize + 2 * x])
                .collect();
            let buf = vq3d_colmap::poses::npy_bytes(&[h2 as u64, w2 as u64], half.iter().copied()).unwrap();
            std::fs::write(depth.join(format!("frame_{f:06}.npy")), buf).unwrap();
        }
    }
    std::fs::write(dir.join("camera.json"), serde_json::to_string(&s.camera).unwrap()).unwrap();
    // True poses (ours), all frames.
    let mut truth = PoseTable::with_len(N);
    for (i, p) in s.poses.iter().enumerate() {
        truth.set(i, FramePose { cam_from_world: *p, good: true, source: "ground_truth".into() });
    }
    truth.write_json(&dir.join("poses.json")).unwrap();
    // Baseline: 55% of frames posed, a fifth of those failing the quality filter.
    let mut base = PoseTable::with_len(N);
    for (i, p) in s.poses.iter().enumerate() {
        if rng.next() < 0.55 {
            base.set(i, FramePose { cam_from_world: *p, good: rng.next() > 0.2, source: "npy".into() });
        }
    }
    std::fs::create_dir_all(dir.join("baseline")).unwrap();
    base.write_npy(&dir.join("baseline")).unwrap();
    base
}

fn pinhole() -> Camera {
    Camera { id: 1, model: CameraModel::Pinhole, width: W, height: H, params: vec![125.0, 125.0, 80.0, 60.0] }
}

fn fisheye() -> Camera {
    // Ego4D-like RADIAL_FISHEYE (their 1920×1080 values scaled to 160×120 width).
    Camera { id: 1, model: CameraModel::RadialFisheye, width: W, height: H, params: vec![85.4, 80.0, 60.0, 0.30, 0.22] }
}

fn run_localize(dir: &Path, poses: &Path, extra: &[&str]) -> Value {
    let out = dir.join("pred.json");
    let mut args: Vec<String> = [
        "localize",
        "--annotations",
        dir.join("annotations.json").to_str().unwrap(),
        "--tracks",
        dir.join("tracks.json").to_str().unwrap(),
        "--poses",
        poses.to_str().unwrap(),
        "--depth",
        dir.join("depth").to_str().unwrap(),
        "--intrinsics",
        dir.join("camera.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    serde_json::from_str(&common::run_ok(&args)).unwrap()
}

fn scores(dir: &Path, conv: &str) -> Value {
    let p = dir.join("pred.json");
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

#[test]
fn true_poses_and_depth_succeed_within_a_centimetre() {
    for (name, cam) in [("pinhole", pinhole()), ("fisheye", fisheye())] {
        let dir = tempfile::tempdir().unwrap();
        let s = scene(cam);
        write_clip(&s, dir.path(), &mut Lcg(7));
        let summary = run_localize(dir.path(), &dir.path().join("poses.json"), &[]);
        assert_eq!(summary["answered"], 12, "{name}: {summary}");
        assert_eq!(summary["by_source"]["map"], 12, "{name}: {summary}");
        let e = scores(dir.path(), "egoloc");
        assert_eq!(e["succ"].as_f64(), Some(100.0), "{name}: {e}");
        assert_eq!(e["succ_star"].as_f64(), Some(100.0), "{name}: {e}");
        assert_eq!(e["qwp"].as_f64(), Some(100.0), "{name}: {e}");
        assert!(e["l2"].as_f64().unwrap() <= 0.01, "{name}: {e}");
        // The scripts' angle is NaN (null) when a cosine rounds past 1; the clamped one is not.
        assert!(e["angle_clamped"].as_f64().unwrap() < 0.01, "{name}: {e}");
        assert!(e["angle"].is_null() || e["angle"] == e["angle_clamped"], "{name}: {e}");
        // Ego4D's convention scores the same file: its L2 (annotation-frame keys) agrees.
        let g = scores(dir.path(), "ego4d");
        assert!(g["l2"].as_f64().unwrap() <= 0.01, "{name}: {g}");
        assert_eq!(g["qwp"].as_f64(), Some(100.0), "{name}: {g}");
        assert!(g["angle_clamped"].as_f64().unwrap() < 0.01, "{name}: {g}");
        println!("{name}: egoloc {e}\n{name}: ego4d {g}");
    }
}

#[test]
fn every_frame_choice_and_triangulation_agree_with_truth() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(pinhole());
    write_clip(&s, dir.path(), &mut Lcg(11));
    let poses = dir.path().join("poses.json");
    for extra in [
        vec!["--frame", "mean"],
        vec!["--frame", "median"],
        vec!["--frame", "weighted"],
        vec!["--depth-source", "triangulate"],
    ] {
        let summary = run_localize(dir.path(), &poses, &extra);
        assert_eq!(summary["answered"], 12, "{extra:?}: {summary}");
        let e = scores(dir.path(), "egoloc");
        assert!(e["l2"].as_f64().unwrap() <= 0.01, "{extra:?}: {e}");
        assert_eq!(e["succ"].as_f64(), Some(100.0), "{extra:?}: {e}");
        let pred = AnnotationFile::read(&dir.path().join("pred.json")).unwrap();
        let (_, q) = pred.queries().next().unwrap();
        let want = if extra[0] == "--depth-source" { "triangulate" } else { "map" };
        assert_eq!(q["pred_depth_source"], want);
    }
}

/// Independent count: queries whose query frame has a good pose and with some track frame
/// that has a good pose (every track box is inside the image and has depth here).
fn expected_qwp(s: &Scene, base: &PoseTable) -> (usize, usize) {
    let good = |f: usize| base.get(f).is_some_and(|p| p.good);
    let with_track = s.queries.iter().filter(|q| q.track.iter().any(|(f, _)| good(*f))).count();
    let both = s.queries.iter().filter(|q| good(q.query_frame) && q.track.iter().any(|(f, _)| good(*f))).count();
    (with_track, both)
}

#[test]
fn baseline_poses_qwp_is_the_posed_fraction() {
    let mut checked_partial = false;
    for seed in [3u64, 5, 8, 13] {
        let dir = tempfile::tempdir().unwrap();
        let s = scene(pinhole());
        let base = write_clip(&s, dir.path(), &mut Lcg(seed));
        let (with_track, both) = expected_qwp(&s, &base);
        let summary = run_localize(dir.path(), &dir.path().join("baseline"), &[]);
        assert_eq!(summary["answered"].as_u64(), Some(with_track as u64), "seed {seed}: {summary}");
        let no_frame =
            summary["unanswered"]["no track frame with a pose and a box inside the image"].as_u64().unwrap_or(0);
        assert_eq!(no_frame as usize, 12 - with_track, "seed {seed}: {summary}");
        for conv in ["egoloc", "ego4d"] {
            let e = scores(dir.path(), conv);
            let want = both as f64 / 12.0 * 100.0;
            assert!((e["qwp"].as_f64().unwrap() - want).abs() < 1e-12, "seed {seed} {conv}: {e} vs {want}");
            assert_eq!(e["with_estimate"].as_u64(), Some(with_track as u64));
        }
        checked_partial |= both > 0 && both < 12;
    }
    assert!(checked_partial, "no seed gave a partial QwP");
}

#[test]
fn submission_has_the_test_server_layout() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(pinhole());
    write_clip(&s, dir.path(), &mut Lcg(3));
    let sub = dir.path().join("submission.json");
    run_localize(dir.path(), &dir.path().join("baseline"), &["--submission", sub.to_str().unwrap()]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&sub).unwrap()).unwrap();
    assert_eq!(v["challenge"], "ego4d_vq3d_challenge");
    let clip = &v["videos"][0]["clips"][0];
    assert_eq!(clip["annotations"][0], json!({}));
    assert_eq!(clip["annotations"][1]["annotation_uid"], "ann-1");
    let sets = clip["annotations"][1]["query_sets"].as_object().unwrap();
    assert_eq!(sets.len(), 12);
    for q in sets.values() {
        let keys: Vec<&String> = q.as_object().unwrap().keys().collect();
        assert_eq!(keys, ["pred_3d_vec_query_frame", "pred_3d_vec_world", "query_frame_pose"]);
        if q["query_frame_pose"].is_array() {
            assert_eq!(q["query_frame_pose"].as_array().unwrap().len(), 4);
            assert!(q["pred_3d_vec_query_frame"].is_array());
        }
    }
}

/// The `sfm` source through the library: a COLMAP model whose images observe points on each
/// object's centre plane.
#[test]
fn sfm_points_give_the_depth() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(pinhole());
    write_clip(&s, dir.path(), &mut Lcg(3));
    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, pinhole());
    let mut next_point = 1u64;
    for (i, p) in s.poses.iter().enumerate() {
        let mut img = Image {
            id: i as u32 + 1,
            cam_from_world: *p,
            camera_id: 1,
            name: format!("frame_{i:06}.jpg"),
            points2d: vec![],
        };
        for q in &s.queries {
            let Some(b) = q.track.iter().find(|t| t.0 == i).map(|t| t.1) else { continue };
            let c = p.transform_point(&q.object);
            // Three points at the object's depth inside the box, one far outlier outside it.
            for (dx, dy) in [(0.0, 0.0), (0.03, 0.01), (-0.02, 0.02)] {
                let x_cam = Vector3::new(c.x + dx, c.y + dy, c.z);
                let uv = pinhole().project(&x_cam).unwrap();
                assert!(uv.x > b[0] && uv.x < b[1]);
                let xyz = p.inverse().transform_point(&x_cam);
                img.points2d.push(Point2D::new(uv, Some(next_point)));
                rec.points3d
                    .insert(next_point, Point3D { id: next_point, xyz, rgb: [0; 3], error: 0.1, track: vec![] });
                next_point += 1;
            }
        }
        img.points2d.push(Point2D::new(Vector2::new(1.0, 1.0), None));
        rec.images.insert(img.id, img);
    }
    let sfm = std::sync::Arc::new(SfmIndex::new(&[rec]));
    let mut file = AnnotationFile::read(&dir.path().join("annotations.json")).unwrap();
    let tracks = Predictions::read(&dir.path().join("tracks.json")).unwrap();
    let truth = PoseTable::read_any(&dir.path().join("poses.json"), None).unwrap();
    let opts = Options { depth_source: DepthSource::Sfm, frame: FrameChoice::Last, ..Options::default() };
    let summary = localize_annotations(&mut file, &tracks, None, &opts, |_, _| {
        Ok(Ok(ClipData { poses: truth.clone(), camera: pinhole(), depth: None, sfm: Some(sfm.clone()) }))
    })
    .unwrap();
    assert_eq!(summary.answered, 12, "{summary:?}");
    assert_eq!(summary.by_source.get("sfm"), Some(&12));
    let e = evaluate(&file, Convention::Egoloc).unwrap();
    assert!(e.scores.l2.unwrap() <= 0.01, "{:?}", e.scores);
    assert_eq!(e.scores.succ, Some(100.0));
    // Without the model every query is unanswered, with the reason counted.
    let mut file = AnnotationFile::read(&dir.path().join("annotations.json")).unwrap();
    let summary = localize_annotations(&mut file, &tracks, None, &opts, |_, _| {
        Ok(Ok(ClipData { poses: truth.clone(), camera: pinhole(), depth: Some(DepthStore::default()), sfm: None }))
    })
    .unwrap();
    assert_eq!(summary.answered, 0);
    assert_eq!(summary.unanswered.values().sum::<usize>(), 12);
}

#[test]
fn fisheye_unproject_project_is_identity_over_the_image() {
    // Ego4D's real 1920×1080 RADIAL_FISHEYE intrinsics (scan_to_intrinsics_egoloc.json).
    let cam = Camera {
        id: 1,
        model: CameraModel::RadialFisheye,
        width: 1920,
        height: 1080,
        params: vec![1024.8266155770132, 960.0, 540.0, 0.30255376114399013, 0.22426695094136556],
    };
    let mut worst: f64 = 0.0;
    for j in 0..=54 {
        for i in 0..=96 {
            let uv = Vector2::new(i as f64 * 20.0, j as f64 * 20.0);
            let ray = cam.unproject(&uv).unwrap_or_else(|| panic!("no ray at {uv}"));
            assert_eq!(ray.z, 1.0);
            let back = cam.project(&(ray * 2.5)).unwrap();
            worst = worst.max((back - uv).norm());
        }
    }
    println!("fisheye unproject∘project worst error: {worst:e} px");
    assert!(worst <= 1e-9, "worst {worst} px");
}

#[test]
fn bad_inputs_fail_clearly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(pinhole());
    write_clip(&s, dir.path(), &mut Lcg(3));
    std::fs::write(dir.path().join("tracks.json"), r#"{"dataset_uids": ["a"], "predicted_response_track": []}"#)
        .unwrap();
    let out = dir.path().join("pred.json");
    let r = common::run_bin([
        "localize",
        "--annotations",
        dir.path().join("annotations.json").to_str().unwrap(),
        "--tracks",
        dir.path().join("tracks.json").to_str().unwrap(),
        "--poses",
        dir.path().join("poses.json").to_str().unwrap(),
        "--depth",
        dir.path().join("depth").to_str().unwrap(),
        "--intrinsics",
        dir.path().join("camera.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("tracks.json") && err.contains("1 dataset_uids but 0"), "{err}");
    assert!(!out.exists());
    // A corrupt depth file is an error naming it, not a silent miss.
    let s2 = scene(pinhole());
    write_clip(&s2, dir.path(), &mut Lcg(3));
    let f = s2.queries[0].track.last().unwrap().0;
    let bad = std::fs::read_dir(dir.path().join("depth"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| vq3d_colmap::poses::frame_index_from_name(p.file_name().unwrap().to_str().unwrap()) == Some(f))
        .unwrap();
    std::fs::write(&bad, b"Pf\n160 120\n-1\n\0\0\0").unwrap();
    let r = common::run_bin([
        "localize",
        "--annotations",
        dir.path().join("annotations.json").to_str().unwrap(),
        "--tracks",
        dir.path().join("tracks.json").to_str().unwrap(),
        "--poses",
        dir.path().join("poses.json").to_str().unwrap(),
        "--depth",
        dir.path().join("depth").to_str().unwrap(),
        "--intrinsics",
        dir.path().join("camera.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let err = String::from_utf8_lossy(&r.stderr);
    let named = err.contains(bad.file_name().unwrap().to_str().unwrap());
    assert!(named && (err.contains("truncated") || err.contains("not an npy file")), "{err}");
    assert!(!out.exists());
}

/// `--poses` takes every pose format with rotations and frames: the true poses as a TUM
/// trajectory and as a COLMAP model (images `color_%07d.jpg`) answer every query like our
/// poses JSON does (the same L2 to 1e-9 m); a centre list cannot pose a frame, and every query
/// is left unanswered with that reason.
#[test]
fn poses_as_tum_or_a_colmap_model_answer_like_poses_json() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let s = scene(pinhole());
    write_clip(&s, dir.path(), &mut Lcg(7));
    let summary = run_localize(dir.path(), &dir.path().join("poses.json"), &[]);
    assert_eq!(summary["answered"], 12, "{summary}");
    let l2 = scores(dir.path(), "egoloc")["l2"].as_f64().unwrap();
    let tum = dir.path().join("poses_tum.txt");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&tum).unwrap());
    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, pinhole());
    let mut centres = String::new();
    for (i, p) in s.poses.iter().enumerate() {
        let w = p.inverse();
        let (q, t) = (w.rotation.quaternion(), w.translation);
        writeln!(f, "{i} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}", t.x, t.y, t.z, q.i, q.j, q.k, q.w)
            .unwrap();
        let name = format!("color_{i:07}.jpg");
        centres += &format!("{name} {} {} {}\n", t.x, t.y, t.z);
        let img = Image { id: i as u32 + 1, cam_from_world: *p, camera_id: 1, name, points2d: vec![] };
        rec.images.insert(img.id, img);
    }
    drop(f);
    let model = dir.path().join("model");
    vq3d_colmap::colmap::model::write_model_bin(&rec, &model).unwrap();
    for poses in [&tum, &model] {
        let summary = run_localize(dir.path(), poses, &[]);
        assert_eq!(summary["answered"], 12, "{}: {summary}", poses.display());
        assert_eq!(summary["by_source"]["map"], 12, "{}: {summary}", poses.display());
        let e = scores(dir.path(), "egoloc");
        assert_eq!(e["succ"].as_f64(), Some(100.0), "{}: {e}", poses.display());
        assert!((e["l2"].as_f64().unwrap() - l2).abs() < 1e-9, "{}: {e} vs {l2}", poses.display());
    }
    let geo = dir.path().join("centres.txt");
    std::fs::write(&geo, centres).unwrap();
    let summary = run_localize(dir.path(), &geo, &[]);
    assert_eq!(summary["answered"], 0, "{summary}");
    assert_eq!(summary["unanswered"]["clip inputs missing"], 12, "{summary}");
    let pred = std::fs::read_to_string(dir.path().join("pred.json")).unwrap();
    assert!(pred.contains("centres.txt") && pred.contains("rotations are needed"), "{pred}");
}
