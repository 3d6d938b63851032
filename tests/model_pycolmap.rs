//! COLMAP 4.2.1's own files, from the real pycolmap (installed by `docker/install-deps.sh`; found
//! through `VQ3D_PYCOLMAP_PYTHON`; under `VQ3D_REQUIRE_COLMAP=1` its absence fails): pycolmap
//! reconstructs a small synthetic clip (`synth`, 36 frames, 320×240, PINHOLE; extract_features,
//! match_sequential, incremental_mapping), and
//! - our readers give every camera, rig, frame, image (pose, 2D points) and point (track) that
//!   pycolmap itself reads, bit for bit (a small Python dump, doubles as their bits);
//! - `.bin → .txt → .bin` by `vq3d-colmap convert` is byte-identical to pycolmap's
//!   `write_text` / `write_binary`, for its model and for one of ours with a multi-camera rig;
//! - the 3.8 layout (`convert --write-format 3.8`) is read by the real COLMAP 3.8, and back in
//!   3.12's layout by pycolmap, with the same poses;
//! - its `database.db` reads natively (cameras, images, keypoint counts, verified pairs);
//! - `inspect`, `compare`, `register` (models/ in the input's layout or `--write-format 3.8`)
//!   and `localize` run on it through the real binary.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use vq3d_colmap::colmap::database::Database;
use vq3d_colmap::colmap::model::random::{RandomModel, random_rig_reconstruction};
use vq3d_colmap::colmap::model::{ModelLayout, Reconstruction, SensorId, SensorType, read_model, write_model_bin};
use vq3d_colmap::geometry::Rigid3;

/// pycolmap 4.2.1's pipeline as a new user runs it (CPU; PINHOLE through `reader_options`), on
/// one thread with a fixed seed: with its default threads it gave one model on 36 frames here in
/// every run tried, but two (32 + 24 frames) once in CI, so the run is made repeatable, and the
/// test below reads the number of sub-models from what pycolmap wrote rather than assuming one.
const RECONSTRUCT_PY: &str = r#"
import sys, pathlib, pycolmap
images, ws = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
db = ws / "database.db"
pycolmap.set_random_seed(0)
ro = pycolmap.ImageReaderOptions()
ro.camera_model = "PINHOLE"
eo = pycolmap.FeatureExtractionOptions()
eo.num_threads = 1
mo = pycolmap.FeatureMatchingOptions()
mo.num_threads = 1
po = pycolmap.IncrementalPipelineOptions()
po.num_threads = 1
pycolmap.extract_features(db, images, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=ro,
                          extraction_options=eo, device=pycolmap.Device.cpu)
pycolmap.match_sequential(db, matching_options=mo, device=pycolmap.Device.cpu)
(ws / "sparse").mkdir()
recs = pycolmap.incremental_mapping(db, images, ws / "sparse", options=po)
print({k: r.num_reg_images() for k, r in recs.items()})
"#;

/// Everything pycolmap reads from a model folder, doubles as their IEEE bits (exact compare).
const DUMP_PY: &str = r#"
import sys, json, struct, pycolmap
def b(v): return struct.unpack('<Q', struct.pack('<d', float(v)))[0]
def pose(r):
    x, y, z, w = r.rotation.quat
    return [b(w), b(x), b(y), b(z)] + [b(v) for v in r.translation]
def sensor(s): return [s.type.name, s.id]
rec = pycolmap.Reconstruction(sys.argv[1])
out = {
    "cameras": {str(i): [c.model.name, c.width, c.height, [b(p) for p in c.params]] for i, c in rec.cameras.items()},
    "rigs": {str(i): [sensor(r.ref_sensor_id) if r.num_sensors() > 0 else None,
                      [[sensor(s), None if p is None else pose(p)] for s, p in r.non_ref_sensors.items()]]
             for i, r in rec.rigs.items()},
    "frames": {str(i): [f.rig_id, pose(f.rig_from_world),
                        [[d.sensor_id.type.name, d.sensor_id.id, d.id] for d in f.data_ids]]
               for i, f in rec.frames.items() if f.has_pose},
    "images": {str(i): [im.camera_id, im.name, im.frame_id, pose(im.cam_from_world()),
                        [[b(p.xy[0]), b(p.xy[1]), p.point3D_id] for p in im.points2D]]
               for i, im in rec.images.items() if im.has_pose},
    "points": {str(i): [[b(v) for v in p.xyz], [int(c) for c in p.color], b(p.error),
                        [[e.image_id, e.point2D_idx] for e in p.track.elements]]
               for i, p in rec.points3D.items()},
    "stats": {"reg_images": rec.num_reg_images(), "points": rec.num_points3D(),
              "observations": rec.compute_num_observations(), "rigs": rec.num_rigs(),
              "frames": rec.num_reg_frames()},
}
json.dump(out, sys.stdout)
"#;

/// pycolmap reads argv[1] and writes it as text into argv[2] and as binary into argv[3].
const REWRITE_PY: &str = r#"
import sys, os, pycolmap
rec = pycolmap.Reconstruction(sys.argv[1])
for out, write in ((sys.argv[2], rec.write_text), (sys.argv[3], rec.write_binary)):
    os.makedirs(out, exist_ok=True)
    write(out)
"#;

/// What pycolmap reads from a database: cameras, images, keypoints per image, verified pairs.
const DATABASE_PY: &str = r#"
import sys, json, struct, pycolmap
def b(v): return struct.unpack('<Q', struct.pack('<d', float(v)))[0]
db = pycolmap.Database.open(sys.argv[1])
pairs, geoms = db.read_two_view_geometries()
json.dump({
    "cameras": {str(c.camera_id): [c.model.name, c.width, c.height, [b(p) for p in c.params]]
                for c in db.read_all_cameras()},
    "images": {str(i.image_id): [i.name, i.camera_id, db.num_keypoints_for_image(i.image_id)]
               for i in db.read_all_images()},
    "verified": {str(p): len(g.inlier_matches) for p, g in zip(pairs, geoms) if len(g.inlier_matches) > 0},
    "rigs": db.num_rigs(), "frames": db.num_frames(),
}, sys.stdout)
"#;

const CLIP_ARGS: &[&str] = &["--frames", "36", "--width", "320", "--height", "240", "--seed", "5", "--queries", "3"];

/// The clip and pycolmap's workspace (`database.db`, `sparse/0`), made once per run.
fn pycolmap_workspace(py: &Path) -> (PathBuf, PathBuf) {
    let clip = common::synth_clip("pyclip36", CLIP_ARGS);
    let ws = common::cached("pyclip36-pycolmap-4.2.1-t1", |dir| {
        common::run_python(py, RECONSTRUCT_PY, &[&clip.join("images"), dir]);
    });
    (clip, ws)
}

fn dump(py: &Path, model: &Path) -> Value {
    serde_json::from_str(&common::run_python(py, DUMP_PY, &[model])).unwrap()
}

fn bits(v: f64) -> u64 {
    v.to_bits()
}

fn pose_bits(r: &Rigid3) -> Vec<u64> {
    let q = r.rotation.quaternion();
    [q.w, q.i, q.j, q.k, r.translation.x, r.translation.y, r.translation.z].map(bits).to_vec()
}

fn u64s(v: &Value) -> Vec<u64> {
    v.as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect()
}

fn sensor(v: &Value) -> SensorId {
    let kind = SensorType::from_name(v[0].as_str().unwrap()).unwrap();
    SensorId { kind, id: v[1].as_u64().unwrap() as u32 }
}

/// Every field of `ours` equals pycolmap's reading of the same folder, bit for bit.
fn assert_same_as_pycolmap(ours: &Reconstruction, theirs: &Value, what: &str) {
    assert_eq!(ours.layout, ModelLayout::Colmap312, "{what}");
    let t = &theirs["cameras"];
    assert_eq!(ours.cameras.len(), t.as_object().unwrap().len(), "{what}: cameras");
    for (id, c) in &ours.cameras {
        let tc = &t[id.to_string()];
        assert_eq!(c.model.name(), tc[0], "{what}: camera {id}");
        assert_eq!((c.width, c.height), (tc[1].as_u64().unwrap(), tc[2].as_u64().unwrap()), "{what}: camera {id}");
        assert_eq!(c.params.iter().map(|&p| bits(p)).collect::<Vec<_>>(), u64s(&tc[3]), "{what}: camera {id}");
    }
    let t = &theirs["rigs"];
    assert_eq!(ours.rigs.len(), t.as_object().unwrap().len(), "{what}: rigs");
    for (id, r) in &ours.rigs {
        let tr = &t[id.to_string()];
        assert_eq!(r.ref_sensor, (!tr[0].is_null()).then(|| sensor(&tr[0])), "{what}: rig {id}");
        let theirs: BTreeMap<SensorId, Option<Vec<u64>>> =
            tr[1].as_array().unwrap().iter().map(|s| (sensor(&s[0]), (!s[1].is_null()).then(|| u64s(&s[1])))).collect();
        let mine: BTreeMap<SensorId, Option<Vec<u64>>> =
            r.sensors.iter().map(|(s, p)| (*s, p.as_ref().map(pose_bits))).collect();
        assert_eq!(mine, theirs, "{what}: rig {id}");
    }
    let t = &theirs["frames"];
    assert_eq!(ours.frames.len(), t.as_object().unwrap().len(), "{what}: frames");
    for (id, f) in &ours.frames {
        let tf = &t[id.to_string()];
        assert_eq!(f.rig_id as u64, tf[0].as_u64().unwrap(), "{what}: frame {id}");
        assert_eq!(pose_bits(&f.rig_from_world), u64s(&tf[1]), "{what}: frame {id} rig_from_world");
        let data: Vec<(SensorId, u64)> = tf[2]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| (sensor(&Value::Array(vec![d[0].clone(), d[1].clone()])), d[2].as_u64().unwrap()))
            .collect();
        let mine: Vec<(SensorId, u64)> = f.data_ids.iter().map(|d| (d.sensor, d.id)).collect();
        let mut sorted = data.clone();
        sorted.sort();
        assert_eq!(mine, sorted, "{what}: frame {id} data");
    }
    let t = &theirs["images"];
    assert_eq!(ours.images.len(), t.as_object().unwrap().len(), "{what}: images");
    let frame_of: BTreeMap<u32, u32> = ours.frames.values().flat_map(|f| f.image_ids().map(|i| (i, f.id))).collect();
    for (id, im) in &ours.images {
        let ti = &t[id.to_string()];
        assert_eq!(im.camera_id as u64, ti[0].as_u64().unwrap(), "{what}: image {id}");
        assert_eq!(im.name, ti[1], "{what}: image {id}");
        assert_eq!(frame_of[id] as u64, ti[2].as_u64().unwrap(), "{what}: image {id} frame");
        assert_eq!(pose_bits(&im.cam_from_world), u64s(&ti[3]), "{what}: image {id} cam_from_world");
        let pts = ti[4].as_array().unwrap();
        assert_eq!(im.points2d.len(), pts.len(), "{what}: image {id}");
        for (k, (p, tp)) in im.points2d.iter().zip(pts).enumerate() {
            let want = (tp[0].as_u64().unwrap(), tp[1].as_u64().unwrap(), tp[2].as_u64().unwrap());
            assert_eq!((bits(p.xy.x), bits(p.xy.y), p.point3d_id), want, "{what}: image {id} 2D point {k}");
        }
    }
    let t = &theirs["points"];
    assert_eq!(ours.points3d.len(), t.as_object().unwrap().len(), "{what}: points");
    for (id, p) in &ours.points3d {
        let tp = &t[id.to_string()];
        assert_eq!(p.xyz.iter().map(|&v| bits(v)).collect::<Vec<_>>(), u64s(&tp[0]), "{what}: point {id}");
        assert_eq!(p.rgb.iter().map(|&c| c as u64).collect::<Vec<_>>(), u64s(&tp[1]), "{what}: point {id}");
        assert_eq!(bits(p.error), tp[2].as_u64().unwrap(), "{what}: point {id}");
        let track: Vec<(u64, u64)> =
            tp[3].as_array().unwrap().iter().map(|e| (e[0].as_u64().unwrap(), e[1].as_u64().unwrap())).collect();
        let mine: Vec<(u64, u64)> = p.track.iter().map(|e| (e.image_id as u64, e.point2d_idx as u64)).collect();
        assert_eq!(mine, track, "{what}: point {id} track");
    }
}

#[test]
fn pycolmap_models_read_natively_and_equal_what_pycolmap_reads() {
    let Some(py) = common::require_pycolmap("pycolmap_models_read_natively_and_equal_what_pycolmap_reads") else {
        return;
    };
    let (_clip, ws) = pycolmap_workspace(&py);
    let model = ws.join("sparse/0");
    assert!(model.join("rigs.bin").is_file() && model.join("frames.bin").is_file());
    let theirs = dump(&py, &model);
    let ours = read_model(&model).unwrap();
    assert!(ours.images.len() >= 30, "pycolmap registered only {} of 36", ours.images.len());
    assert_same_as_pycolmap(&ours, &theirs, "pycolmap's sparse/0");
    // pycolmap's text files of the same model.
    let tmp = tempfile::tempdir().unwrap();
    let (txt, bin) = (tmp.path().join("txt"), tmp.path().join("bin"));
    common::run_python(&py, REWRITE_PY, &[&model, &txt, &bin]);
    let from_txt = read_model(&txt).unwrap();
    assert_same_as_pycolmap(&from_txt, &dump(&py, &txt), "pycolmap's text");
    assert_eq!(from_txt, ours);
    // A model of ours with a three-camera rig and an IMU, as pycolmap reads it.
    let rig = random_rig_reconstruction(&RandomModel { seed: 12, cameras: 3, images: 12, ..Default::default() });
    let d = tmp.path().join("rig");
    write_model_bin(&rig, &d).unwrap();
    assert_same_as_pycolmap(&rig, &dump(&py, &d), "our rig model");
}

fn assert_same_files(ours: &Path, theirs: &Path, ext: &str) {
    for n in ["rigs", "cameras", "frames", "images", "points3D"] {
        let f = format!("{n}.{ext}");
        let (a, b) = (std::fs::read(ours.join(&f)).unwrap(), std::fs::read(theirs.join(&f)).unwrap());
        if a != b {
            let at = a.iter().zip(&b).position(|(x, y)| x != y).unwrap_or(a.len().min(b.len()));
            let lo = at.saturating_sub(60);
            panic!(
                "{} differs from pycolmap's at byte {at} (ours {} bytes, pycolmap {}):\nours:     {:?}\npycolmap: {:?}",
                ours.join(&f).display(),
                a.len(),
                b.len(),
                String::from_utf8_lossy(&a[lo..(at + 60).min(a.len())]),
                String::from_utf8_lossy(&b[lo..(at + 60).min(b.len())])
            );
        }
    }
}

#[test]
fn bin_txt_bin_is_byte_identical_to_pycolmaps_writer_and_3_8_tools_read_the_conversion() {
    let Some(py) = common::require_pycolmap("bin_txt_bin_is_byte_identical_to_pycolmaps_writer") else {
        return;
    };
    let (_clip, ws) = pycolmap_workspace(&py);
    let tmp = tempfile::tempdir().unwrap();
    let rig = random_rig_reconstruction(&RandomModel { seed: 13, cameras: 2, images: 30, ..Default::default() });
    write_model_bin(&rig, &tmp.path().join("rig")).unwrap();
    for (name, src) in [("pycolmap", ws.join("sparse/0")), ("rig", tmp.path().join("rig"))] {
        let d = tmp.path().join(name);
        let (t1, b2, o1, o2) = (d.join("t1"), d.join("b2"), d.join("o1"), d.join("o2"));
        // pycolmap: bin → txt, then that txt → bin.
        common::run_python(&py, REWRITE_PY, &[&src, &t1, &d.join("unused")]);
        common::run_python(&py, REWRITE_PY, &[&t1, &d.join("unused2"), &b2]);
        // Ours, through the binary.
        common::run_ok(["convert".as_ref(), src.as_os_str(), o1.as_os_str(), "--output-type".as_ref(), "txt".as_ref()]);
        common::run_ok(["convert".as_ref(), o1.as_os_str(), o2.as_os_str(), "--output-type".as_ref(), "bin".as_ref()]);
        assert_same_files(&o1, &t1, "txt");
        assert_same_files(&o2, &b2, "bin");
    }
    if !common::require_colmap("bin_txt_bin_is_byte_identical_to_pycolmaps_writer") {
        return;
    }
    // To COLMAP 3.8's layout: the real COLMAP 3.8 reads it; back to 3.12's, pycolmap reads it.
    let src = ws.join("sparse/0");
    let (m38, m312) = (tmp.path().join("m38"), tmp.path().join("m312"));
    let out = common::run_ok([
        "convert".as_ref(),
        src.as_os_str(),
        m38.as_os_str(),
        "--write-format".as_ref(),
        "3.8".as_ref(),
    ]);
    assert!(out.contains("COLMAP 3.8 layout"), "{out}");
    assert!(!m38.join("rigs.bin").exists() && m38.join("images.bin").is_file());
    let o = Command::new("colmap").args(["model_analyzer", "--path", m38.to_str().unwrap()]).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let ours = read_model(&src).unwrap();
    assert!(o.status.success(), "{text}");
    assert!(text.contains(&format!("Registered images: {}", ours.images.len())), "{text}");
    assert!(text.contains(&format!("Points: {}", ours.points3d.len())), "{text}");
    common::run_ok(["convert".as_ref(), m38.as_os_str(), m312.as_os_str(), "--write-format".as_ref(), "3.12".as_ref()]);
    let theirs = dump(&py, &m312);
    assert_eq!(theirs["stats"]["reg_images"].as_u64().unwrap() as usize, ours.images.len());
    let back = read_model(&m312).unwrap();
    assert_same_as_pycolmap(&back, &theirs, "3.12 → 3.8 → 3.12");
    // COLMAP 3.8 normalizes quaternions when it reads and writes: equal to the last bits.
    for (id, im) in &ours.images {
        let b = &back.images[id];
        assert_eq!((b.name.as_str(), b.camera_id, &b.points2d), (im.name.as_str(), im.camera_id, &im.points2d));
        assert!((b.cam_from_world.rotation.coords - im.cam_from_world.rotation.coords).norm() < 1e-15);
        assert_eq!(b.cam_from_world.translation, im.cam_from_world.translation);
    }
    assert_eq!(back.points3d, ours.points3d);
}

#[test]
fn pycolmap_database_reads_natively() {
    let Some(py) = common::require_pycolmap("pycolmap_database_reads_natively") else {
        return;
    };
    let (_clip, ws) = pycolmap_workspace(&py);
    let db_path = ws.join("database.db");
    let theirs: Value = serde_json::from_str(&common::run_python(&py, DATABASE_PY, &[&db_path])).unwrap();
    let db = Database::open(&db_path).unwrap();
    assert!(db.user_version() >= 4_000_000, "user_version {}", db.user_version());
    let cams = db.cameras().unwrap();
    assert_eq!(cams.len(), theirs["cameras"].as_object().unwrap().len());
    for (id, c) in &cams {
        let t = &theirs["cameras"][id.to_string()];
        assert_eq!(
            (c.model.name(), c.width, c.height),
            (t[0].as_str().unwrap(), t[1].as_u64().unwrap(), t[2].as_u64().unwrap())
        );
        assert_eq!(c.params.iter().map(|&p| bits(p)).collect::<Vec<_>>(), u64s(&t[3]));
    }
    let images = db.images().unwrap();
    let counts = db.keypoint_counts().unwrap();
    assert_eq!(images.len(), 36);
    for im in &images {
        let t = &theirs["images"][im.id.to_string()];
        assert_eq!((im.name.as_str(), im.camera_id as u64), (t[0].as_str().unwrap(), t[1].as_u64().unwrap()));
        assert_eq!(counts[&im.id], t[2].as_u64().unwrap(), "keypoints of image {}", im.id);
    }
    let verified: BTreeMap<String, u64> = db
        .two_view_geometry_counts()
        .unwrap()
        .into_iter()
        .filter(|p| p.rows > 0)
        .map(|p| (vq3d_colmap::colmap::database::pair_id(p.image_id1, p.image_id2).to_string(), p.rows as u64))
        .collect();
    let want: BTreeMap<String, u64> =
        theirs["verified"].as_object().unwrap().iter().map(|(k, v)| (k.clone(), v.as_u64().unwrap())).collect();
    assert!(!want.is_empty());
    assert_eq!(verified, want);
    // `inspect` on it.
    let j: Value =
        serde_json::from_str(&common::run_ok(["inspect".as_ref(), db_path.as_os_str(), "--json".as_ref()])).unwrap();
    assert_eq!(j["kind"], "database");
    assert_eq!(j["verified_pairs"].as_u64().unwrap() as usize, want.len());
}

#[test]
fn inspect_compare_register_and_localize_run_on_a_pycolmap_model() {
    let Some(py) = common::require_pycolmap("inspect_compare_register_and_localize_run_on_a_pycolmap_model") else {
        return;
    };
    let (clip, ws) = pycolmap_workspace(&py);
    let (sparse, model) = (ws.join("sparse"), ws.join("sparse/0"));
    let theirs = dump(&py, &model);
    let st = &theirs["stats"];
    // inspect: the counts pycolmap gives, and the layout.
    let j: Value =
        serde_json::from_str(&common::run_ok(["inspect".as_ref(), model.as_os_str(), "--json".as_ref()])).unwrap();
    assert_eq!(j["kind"], "model");
    assert_eq!(j["layout"], "3.12");
    for (ours, key) in [
        ("registered_images", "reg_images"),
        ("points", "points"),
        ("observations", "observations"),
        ("rigs", "rigs"),
        ("frames", "frames"),
    ] {
        assert_eq!(j[ours], st[key], "{ours}");
    }
    // The sub-models pycolmap wrote (one in every run seen on one thread; not assumed).
    let k =
        std::fs::read_dir(&sparse).unwrap().filter(|e| e.as_ref().unwrap().path().join("rigs.bin").is_file()).count();
    assert!(k >= 1);
    let text = common::run_ok(["inspect".as_ref(), sparse.as_os_str()]);
    assert!(text.contains("Sparse folder") && text.contains(&format!("{k} sub-models")), "{text}");
    // compare sub-model 0 against the clip's true cameras: every registered frame matched.
    let j: Value = serde_json::from_str(&common::run_ok([
        "compare".as_ref(),
        clip.join("gt/sparse/0").as_os_str(),
        model.as_os_str(),
        "--json".as_ref(),
    ]))
    .unwrap();
    let n = st["reg_images"].as_u64().unwrap();
    assert_eq!(j["posed_in_both"].as_u64().unwrap(), n, "{j}");
    assert_eq!(j["b"]["points3d"], st["points"]);
    // register sub-model 0 through the simulated baseline: models/0 keeps pycolmap's layout, and pycolmap
    // reads it; `--write-format 3.8` writes what COLMAP 3.8 reads.
    let tmp = tempfile::tempdir().unwrap();
    let (reg, reg38, baseline) = (tmp.path().join("reg"), tmp.path().join("reg38"), clip.join("baseline"));
    for (out, extra) in [(&reg, None), (&reg38, Some("3.8"))] {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "register".as_ref(),
            "--model".as_ref(),
            model.as_os_str(),
            "--reference".as_ref(),
            baseline.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ];
        if let Some(f) = extra {
            args.extend::<[&std::ffi::OsStr; 2]>(["--write-format".as_ref(), f.as_ref()]);
        }
        let stdout = common::run_ok(args);
        assert!(stdout.contains("registered"), "{stdout}");
    }
    let moved = reg.join("models/0");
    assert!(moved.join("rigs.bin").is_file() && moved.join("frames.bin").is_file());
    let theirs_moved = dump(&py, &moved);
    assert_same_as_pycolmap(&read_model(&moved).unwrap(), &theirs_moved, "registered model");
    assert_eq!(theirs_moved["stats"]["reg_images"].as_u64().unwrap(), n);
    let flat = reg38.join("models/0");
    assert!(!flat.join("rigs.bin").exists() && flat.join("images.bin").is_file());
    let (a, b) = (read_model(&moved).unwrap(), read_model(&flat).unwrap());
    assert_eq!(b.layout, ModelLayout::Colmap38);
    for (id, im) in &a.images {
        let c = b.images[id].cam_from_world.center();
        assert!((c - im.cam_from_world.center()).norm() < 1e-9, "image {id}");
    }
    if common::require_colmap("inspect_compare_register_and_localize_run_on_a_pycolmap_model") {
        let o = Command::new("colmap").args(["model_analyzer", "--path", flat.to_str().unwrap()]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    // localize: intrinsics from pycolmap's model, depth from the registered 3.12 model's points.
    let pred = tmp.path().join("pred.json");
    let j: Value = serde_json::from_str(&common::run_ok([
        "localize".as_ref(),
        "--annotations".as_ref(),
        clip.join("annotations.json").as_os_str(),
        "--tracks".as_ref(),
        clip.join("tracks.json").as_os_str(),
        "--poses".as_ref(),
        reg.join("poses.json").as_os_str(),
        "--intrinsics".as_ref(),
        model.as_os_str(),
        "--depth-source".as_ref(),
        "sfm".as_ref(),
        "--sfm-model".as_ref(),
        reg.join("models").as_os_str(),
        "--out".as_ref(),
        pred.as_os_str(),
        "--json".as_ref(),
    ]))
    .unwrap();
    assert_eq!(j["total"], 3, "{j}");
    assert!(j["answered"].as_u64().unwrap() >= 1, "{j}");
    assert!(pred.is_file());
}
