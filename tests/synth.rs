//! Acceptance tests of `vq3d-colmap synth` that need no COLMAP: determinism, the ground truth's
//! consistency (object centres inside their boxes, depth equal to the ray's z-distance), the
//! Ego4D layouts, and bad options.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn all_files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--frames",
        "24",
        "--width",
        "96",
        "--height",
        "72",
        "--seed",
        "5",
        "--blur-fraction",
        "0.2",
        "--exposure-jitter",
        "0.1",
        "--track-noise-px",
        "2",
        "--track-miss",
        "0.2",
    ];
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for d in [&a, &b] {
        let mut v = vec!["synth", "--out", d.to_str().unwrap()];
        v.extend(args);
        common::run_ok(v);
    }
    let (fa, fb) = (all_files(&a), all_files(&b));
    assert!(fa.len() > 24 * 3, "expected images, depth and ground truth files, found {}", fa.len());
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{} differs between two runs with the same seed", k.display());
    }
    // A different seed gives a different clip.
    let c = tmp.path().join("c");
    let mut v = vec!["synth", "--out", c.to_str().unwrap()];
    v.extend(args);
    *v.iter_mut().find(|s| **s == "5").unwrap() = "6";
    common::run_ok(v);
    assert_ne!(all_files(&c)[Path::new("images/frame_000000.jpg")], fa[Path::new("images/frame_000000.jpg")]);
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

fn v3(v: &serde_json::Value) -> nalgebra::Vector3<f64> {
    match v {
        serde_json::Value::Array(a) => {
            nalgebra::Vector3::new(a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap())
        }
        _ => nalgebra::Vector3::new(v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap(), v["z"].as_f64().unwrap()),
    }
}

fn camera_of(meta: &serde_json::Value) -> vq3d_colmap::colmap::model::Camera {
    use vq3d_colmap::colmap::camera_models::CameraModel;
    vq3d_colmap::colmap::model::Camera {
        id: 1,
        model: CameraModel::from_name(meta["camera"]["model"].as_str().unwrap()).unwrap(),
        width: meta["width"].as_u64().unwrap(),
        height: meta["height"].as_u64().unwrap(),
        params: meta["camera"]["params"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect(),
    }
}

/// A small fisheye clip.
fn small_fisheye_clip() -> PathBuf {
    common::synth_clip(
        "synth-small-fisheye-160x120-60f-s4",
        &["--frames", "60", "--width", "160", "--height", "120", "--seed", "4", "--camera-model", "RADIAL_FISHEYE"],
    )
}

/// A small clip with every ground-truth file, shared by the tests below.
fn small_clip() -> PathBuf {
    common::synth_clip(
        "synth-small-160x120-60f-s3",
        &["--frames", "60", "--width", "160", "--height", "120", "--seed", "3", "--queries", "3"],
    )
}

fn query_sets(ann: &serde_json::Value) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    for v in ann["videos"].as_array().unwrap() {
        for c in v["clips"].as_array().unwrap() {
            // Ego4D's validation file has annotations without query sets (`{}`).
            for a in c["annotations"].as_array().unwrap() {
                let Some(sets) = a.get("query_sets").and_then(|s| s.as_object()) else { continue };
                for (k, q) in sets {
                    out.push((k.clone(), q.clone()));
                }
            }
        }
    }
    out
}

#[test]
fn true_centres_project_inside_every_response_track_box() {
    for clip in [small_clip(), small_fisheye_clip()] {
        centres_inside_boxes(&clip);
    }
}

fn centres_inside_boxes(clip: &Path) {
    let meta = read_json(&clip.join("clip.json"));
    let ann = read_json(&clip.join("annotations.json"));
    let tracks = read_json(&clip.join("tracks.json"));
    let gt = vq3d_colmap::poses::PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let cam = camera_of(&meta);
    let sets = query_sets(&ann);
    assert!(sets.len() >= 3, "expected at least 3 queries, found {}", sets.len());
    let uids: Vec<&str> = tracks["dataset_uids"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    let mut checked = 0;
    for (_, q) in &sets {
        // world = Rz(−90°)·annotation: annotation (x, y, z) → world (y, −x, z).
        let a = v3(&q["3d_annotation_1"]["position"]);
        let world = nalgebra::Vector3::new(a.y, -a.x, a.z);
        let i = uids.iter().position(|u| *u == q["dataset_uid"].as_str().unwrap()).expect("query in tracks.json");
        let boxes = tracks["ground_truth_response_track"][i]["bboxes"].as_array().unwrap();
        assert!(!boxes.is_empty());
        let qf = q["query_frame"].as_u64().unwrap() as usize;
        let mut prev: Option<usize> = None;
        for b in boxes {
            let f = b["fno"].as_u64().unwrap() as usize;
            assert!(f < qf, "track frame {f} is not before the query frame {qf}");
            if let Some(pf) = prev {
                assert_eq!(f, pf + 1, "response track frames must be contiguous");
            }
            prev = Some(f);
            let pose = gt.pose(f, true).unwrap();
            let c = pose.transform_point(&world);
            assert!(c.z > 0.0);
            let uv = cam.project(&c).unwrap();
            let (u, v) = (uv.x, uv.y);
            let (x1, x2, y1, y2) = (
                b["x1"].as_f64().unwrap(),
                b["x2"].as_f64().unwrap(),
                b["y1"].as_f64().unwrap(),
                b["y2"].as_f64().unwrap(),
            );
            assert!(x1 <= u && u <= x2 && y1 <= v && v <= y2, "frame {f}: centre ({u}, {v}) outside box {b}");
            checked += 1;
        }
        // The prepared keys mean what Ego4D means.
        assert_eq!(v3(&q["gt_3d_vec_world_1"]), a);
        assert!((v3(&q["mp_gt_3d_vec_world_1"]) - world).norm() < 1e-12);
        let in_q = gt.pose(qf, true).unwrap().transform_point(&world);
        assert!((v3(&q["gt_3d_vec_1"]) - in_q).norm() < 1e-9);
        assert!((v3(&q["mp_gt_3d_vec_0"]) - in_q).norm() < 1e-9);
    }
    assert!(checked >= 6, "only {checked} track frames");
}

/// Independent ray casting against the scene as `clip.json` describes it (f64); `grow` moves
/// every box face outwards by that much, to find rays that graze an edge.
fn cast(
    scene: &serde_json::Value,
    room: usize,
    o: &nalgebra::Vector3<f64>,
    d: &nalgebra::Vector3<f64>,
    grow: f64,
) -> f64 {
    let r = &scene["rooms"][room];
    let (mn, mx) = (v3(&r["min"]), v3(&r["max"]));
    let mut best = f64::INFINITY;
    for a in 0..3 {
        if d[a].abs() > 1e-15 {
            let bound = if d[a] > 0.0 { mx[a] } else { mn[a] };
            best = best.min((bound - o[a]) / d[a]);
        }
    }
    for b in scene["boxes"].as_array().unwrap() {
        if b["room"].as_u64().unwrap() as usize != room {
            continue;
        }
        let (c, h, yaw) = (v3(&b["center"]), v3(&b["half_size"]), b["yaw"].as_f64().unwrap());
        let (cs, sn) = (yaw.cos(), yaw.sin());
        let q = o - c;
        let lo = nalgebra::Vector3::new(q.x * cs + q.y * sn, -q.x * sn + q.y * cs, q.z);
        let ld = nalgebra::Vector3::new(d.x * cs + d.y * sn, -d.x * sn + d.y * cs, d.z);
        let (mut tn, mut tf) = (f64::NEG_INFINITY, f64::INFINITY);
        for a in 0..3 {
            let hh = h[a] + grow;
            if ld[a].abs() < 1e-15 {
                if lo[a].abs() > hh {
                    tn = f64::INFINITY;
                }
                continue;
            }
            let (t1, t2) = ((-hh - lo[a]) / ld[a], (hh - lo[a]) / ld[a]);
            tn = tn.max(t1.min(t2));
            tf = tf.min(t1.max(t2));
        }
        if tn <= tf && tn > 0.0 && tn < best {
            best = tn;
        }
    }
    best
}

#[test]
fn depth_is_the_z_distance_of_the_ray_through_the_pixel_centre() {
    for clip in [small_clip(), small_fisheye_clip()] {
        depth_matches_rays(&clip);
    }
}

fn depth_matches_rays(clip: &Path) {
    let meta = read_json(&clip.join("clip.json"));
    let gt = vq3d_colmap::poses::PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let (w, h) = (meta["width"].as_u64().unwrap() as usize, meta["height"].as_u64().unwrap() as usize);
    let cam = camera_of(&meta);
    let scene = &meta["scene"];
    let (mut tested, mut ambiguous) = (0, 0);
    for f in (0..meta["frames"].as_u64().unwrap() as usize).step_by(7) {
        let stem = clip.join(format!("depth/frame_{f:06}"));
        let npy = std::fs::read(stem.with_extension("npy")).unwrap();
        let npy = npyz::NpyFile::new(&npy[..]).unwrap();
        assert_eq!(npy.shape(), &[h as u64, w as u64]);
        let depth_m: Vec<f32> = npy.into_vec().unwrap();
        let pfm = std::fs::read(stem.with_extension("pfm")).unwrap();
        assert!(pfm.starts_with(format!("Pf\n{w} {h}\n-1.000000\n").as_bytes()), "PFM header");
        let map = vq3d_colmap::vq3d::depth::parse_pfm(&pfm).unwrap();
        assert_eq!((map.width, map.height), (w, h));
        let mm = map.data;
        let room = meta["frame_room"][f].as_u64().map(|r| r as usize);
        let pose = gt.pose(f, true).unwrap();
        let world_from_cam = pose.inverse();
        for y in (0..h).step_by(5) {
            for x in (0..w).step_by(5) {
                let i = y * w + x;
                assert!((mm[i] / 1000.0 - depth_m[i]).abs() < 1e-6, "pfm (mm) and npy (m) disagree at {x},{y}");
                let Some(room) = room else {
                    assert_eq!(depth_m[i], 0.25);
                    continue;
                };
                let ray_c = cam.unproject(&nalgebra::Vector2::new(x as f64 + 0.5, y as f64 + 0.5)).unwrap();
                assert!((ray_c.z - 1.0).abs() < 1e-12);
                let d = world_from_cam.rotation * ray_c;
                let o = pose.center();
                let t = cast(scene, room, &o, &d, 0.0);
                let (t_in, t_out) = (cast(scene, room, &o, &d, -2e-5), cast(scene, room, &o, &d, 2e-5));
                if (t_in - t_out).abs() > 5e-4 {
                    ambiguous += 1;
                    continue;
                }
                tested += 1;
                assert!(
                    (depth_m[i] as f64 - t).abs() <= 1e-3,
                    "frame {f} pixel ({x}, {y}): depth {} m, ray z-distance {t} m",
                    depth_m[i]
                );
            }
        }
    }
    assert!(tested > 1000 && ambiguous * 100 < tested, "tested {tested}, ambiguous {ambiguous}");
}

#[test]
fn files_follow_the_ego4d_layouts() {
    let clip = small_clip();
    let Some(fx) = common::fixtures("files_follow_the_ego4d_layouts") else { return };
    let ours = read_json(&clip.join("annotations.json"));
    let theirs = read_json(&fx.join("ego4d/vq3d_val.json"));
    let keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(keys(&ours), keys(&theirs));
    assert_eq!(keys(&ours["videos"][0]), keys(&theirs["videos"][0]));
    assert_eq!(keys(&ours["videos"][0]["clips"][0]), keys(&theirs["videos"][0]["clips"][0]));
    let (_, tq) = query_sets(&theirs).into_iter().next().unwrap();
    for (_, q) in query_sets(&ours) {
        for k in keys(&tq) {
            assert!(q.get(&k).is_some(), "query set lacks {k}");
        }
        for a in ["3d_annotation_1", "3d_annotation_2"] {
            for part in ["position", "rotation", "dimension"] {
                assert_eq!(keys(&q[a][part]), vec!["x", "y", "z"]);
            }
        }
        assert!(q["object_title"].is_string());
        for k in ["gt_3d_vec_world_1", "gt_3d_vec_world_2", "gt_3d_vec_1", "gt_3d_vec_2"] {
            assert_eq!(q[k].as_array().map(|a| a.len()), Some(3), "{k}");
        }
    }
    // VQ2D queries like vq_val.json.
    let vq = read_json(&clip.join("vq_queries.json"));
    let tvq = read_json(&fx.join("ego4d/vq_val_vq3d.json"));
    assert_eq!(keys(&vq["videos"][0]["clips"][0]), keys(&tvq["videos"][0]["clips"][0]));
    let tset =
        tvq["videos"][0]["clips"][0]["annotations"][0]["query_sets"].as_object().unwrap().values().next().unwrap();
    let oset =
        vq["videos"][0]["clips"][0]["annotations"][0]["query_sets"].as_object().unwrap().values().next().unwrap();
    assert_eq!(keys(oset), keys(tset));
    assert_eq!(keys(&oset["response_track"][0]), keys(&tset["response_track"][0]));
    // The annotation list like val_annot.json.
    let annot = read_json(&clip.join("vq2d_annot.json"));
    let tannot = read_json(&fx.join("ego4d/val_annot_vq3d.json"));
    assert_eq!(keys(&annot[0]), keys(&tannot[0]));
    // Predictions.
    let tr = read_json(&clip.join("tracks.json"));
    let b = &tr["predicted_response_track"][0][0]["bboxes"][0];
    assert_eq!(keys(b), vec!["fno", "x1", "x2", "y1", "y2"]);
    // Intrinsics like scan_to_intrinsics.json.
    let intr = read_json(&clip.join("intrinsics.json"));
    let ti = read_json(&fx.join("ego4d/scan_to_intrinsics_ego4d.json"));
    let (_, per) = intr.as_object().unwrap().iter().next().unwrap();
    assert_eq!(per.as_object().unwrap().keys().next().unwrap(), "('160', '120')");
    let tk = keys(ti.as_object().unwrap().values().next().unwrap().as_object().unwrap().values().next().unwrap());
    for k in tk {
        assert!(per["('160', '120')"].get(&k).is_some(), "intrinsics lack {k}");
    }
    // Baseline npy pair.
    let base = vq3d_colmap::poses::PoseTable::read_npy(&clip.join("baseline")).unwrap();
    assert_eq!(base.len(), 60);
    let posed = base.num_posed(false);
    assert!((7..=11).contains(&posed), "coverage 0.15 of 60 frames gave {posed} posed frames");
    // The true model.
    let rec = vq3d_colmap::colmap::model::read_model(&clip.join("gt/sparse/0")).unwrap();
    assert_eq!(rec.images.len(), 60);
    assert_eq!(rec.images[&1].name, "frame_000000.jpg");
}

#[test]
fn bad_options_fail_clearly_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("x");
    for (args, needle) in [
        (vec!["--width", "0"], "--width"),
        (vec!["--frames", "30", "--breaks", "3"], "--breaks"),
        (vec!["--baseline-coverage", "1.5"], "--baseline-coverage"),
        (vec!["--fps", "0"], "--fps"),
    ] {
        let mut v = vec!["synth", "--out", out.to_str().unwrap()];
        v.extend(args.iter());
        let o = common::run_bin(&v);
        assert!(!o.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: error should name {needle}: {err}");
        assert!(!out.exists(), "{args:?} left output behind");
    }
    // A folder that is not a synth output is never replaced.
    let mine = tmp.path().join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep").unwrap();
    let o =
        common::run_bin(["synth", "--out", mine.to_str().unwrap(), "--frames", "4", "--width", "32", "--height", "24"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("refusing"));
    assert_eq!(std::fs::read_to_string(mine.join("notes.txt")).unwrap(), "keep");
}
