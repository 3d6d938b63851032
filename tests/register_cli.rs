//! `vq3d-colmap register` end to end on synthetic sub-models written as a COLMAP `sparse/`
//! folder: every output file, the npy pair read back by numpy, and bad input.

mod common;
mod register_support;

use std::path::Path;
use std::process::Command;

use register_support::*;
use vq3d_colmap::colmap::model::{read_model, write_model_bin};
use vq3d_colmap::poses::PoseTable;

fn setup(dir: &Path) -> Vec<vq3d_colmap::geometry::Rigid3> {
    let gt = trajectory(400, 51);
    let (models, _) = submodels(&gt, &[130, 260, 262], &[0.4, 1.0, 1.0, 3.0], 52);
    // Sub-model 2 holds frames 260 and 261 only.
    for (name, rec) in &models {
        write_model_bin(rec, &dir.join("sparse").join(name)).unwrap();
    }
    // Runs of 8 reference frames every 40 (20%), 1 cm / 0.2° noise, every 7th one 2 m off.
    let mut rng = vq3d_colmap::geometry::ransac::SplitMix64::new(53);
    let mut table = PoseTable::with_len(400);
    for f in (0..400).filter(|f| f % 40 < 8).chain([260, 261]) {
        let mut p = perturb(&gt[f], &mut rng, 0.01, 0.2);
        if f % 7 == 0 {
            p = perturb(&gt[f], &mut rng, 2.0, 20.0);
        }
        table.set(f, vq3d_colmap::poses::FramePose { cam_from_world: p, good: true, source: "reference".into() });
    }
    table.frames.resize(420, None);
    table.write_npy(&dir.join("ref")).unwrap();
    gt
}

#[test]
fn register_writes_every_output_and_numpy_reads_the_npy_pair() {
    let dir = tempfile::tempdir().unwrap();
    let gt = setup(dir.path());
    let out = dir.path().join("out");
    let stdout = common::run_ok([
        "register",
        "--model",
        dir.path().join("sparse").to_str().unwrap(),
        "--reference",
        dir.path().join("ref").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--clip-uid",
        "synthetic-clip",
    ]);
    eprintln!("{stdout}");
    assert!(stdout.contains("3 of 4 sub-models registered"), "{stdout}");

    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("registration.json")).unwrap()).unwrap();
    let subs = report["submodels"].as_array().unwrap();
    assert_eq!(subs.len(), 4);
    assert_eq!(subs[2]["registered"], false);
    assert_eq!(subs[2]["num_common"], 2);
    assert!(subs[2]["reason"].as_str().unwrap().contains("only 2 common frame"));
    assert!(subs[0]["common_frames"].as_array().unwrap().len() > 3);
    assert!((subs[3]["world_from_model"]["scale"].as_f64().unwrap() * 3.0 - 1.0).abs() < 0.02);
    assert_eq!(report["num_frames"], 420);

    // Registered models: 0, 1, 3 (not 2); their poses are the truth.
    assert!(!out.join("models/2").exists());
    for k in ["0", "1", "3"] {
        let rec = read_model(&out.join("models").join(k)).unwrap();
        for im in rec.images.values() {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            let (e, r) = pose_error(&im.cam_from_world, &gt[f]);
            assert!(e < 0.03 && r < 0.5, "model {k} frame {f}: {e} m {r}°");
        }
    }

    // Our JSON: sources per frame.
    let poses = PoseTable::read_json(&out.join("poses.json")).unwrap();
    assert_eq!(poses.len(), 420);
    assert_eq!(poses.get(260).unwrap().source, "reference");
    let sources: std::collections::BTreeSet<String> = poses.frames.iter().flatten().map(|p| p.source.clone()).collect();
    assert_eq!(
        sources,
        ["reference", "submodel:0", "submodel:1", "submodel:3"].iter().map(|s| s.to_string()).collect()
    );
    let egoloc = PoseTable::read_egoloc_json(&out.join("egoloc_poses.json"), Some("synthetic-clip")).unwrap();
    let npy = PoseTable::read_npy(&out).unwrap();
    for t in [&egoloc, &npy] {
        assert_eq!(t.len(), poses.len());
        for (a, b) in t.frames.iter().zip(&poses.frames) {
            assert_eq!(a.is_some(), b.is_some());
            if let (Some(a), Some(b)) = (a, b) {
                assert_eq!(a.good, b.good);
                assert!((a.cam_from_world.to_matrix3x4() - b.cam_from_world.to_matrix3x4()).norm() < 1e-9);
            }
        }
    }

    // numpy reads the pair and it matches poses.json.
    let py = r#"
import json, sys
import numpy as np
out = sys.argv[1]
P = np.load(out + '/cameras_pnp_triangulation.npy')
G = np.load(out + '/good_pose_reprojection.npy')
assert P.shape == (420, 3, 4) and P.dtype == np.float64, (P.shape, P.dtype)
assert G.shape == (420,) and G.dtype == np.bool_, (G.shape, G.dtype)
J = json.load(open(out + '/poses.json'))
seen = set()
for f in J['frames']:
    i = f['frame']; seen.add(i)
    assert np.abs(P[i] - np.array(f['cam_from_world'])).max() < 1e-12, i
    assert bool(G[i]) == f['good'], i
for i in range(420):
    if i not in seen:
        assert not G[i] and not P[i].any(), i
print('numpy ok', int(G.sum()))
"#;
    let o =
        Command::new("/usr/bin/python3").args(["-c", py, out.to_str().unwrap()]).output().expect("/usr/bin/python3");
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{s}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(s.contains("numpy ok"), "{s}");
    eprintln!("{s}");
}

#[test]
fn register_bad_input_fails_cleanly_without_outputs() {
    let dir = tempfile::tempdir().unwrap();
    setup(dir.path());
    let sparse = dir.path().join("sparse");
    let geo = dir.path().join("geo.txt");
    std::fs::write(&geo, "frame_000001.jpg 1 2 3\nframe_000002.jpg 1 2 x\n").unwrap();
    let out = dir.path().join("out");
    let o = common::run_bin([
        "register",
        "--model",
        sparse.to_str().unwrap(),
        "--reference",
        geo.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("geo.txt") && err.contains("line 2") && err.contains("name X Y Z"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists());
    // Missing model folder.
    let o = common::run_bin([
        "register",
        "--model",
        dir.path().join("nope").to_str().unwrap(),
        "--reference",
        dir.path().join("ref").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("nope"), "{err}");
    assert!(!out.exists());
    // Centres-only with a method that needs rotations.
    std::fs::write(&geo, "frame_000001.jpg 1 2 3\n").unwrap();
    let o = common::run_bin([
        "register",
        "--model",
        sparse.to_str().unwrap(),
        "--reference",
        geo.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--method",
        "best-frame",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("needs reference rotations"), "{err}");
    assert!(!out.exists());
    // Negative threshold.
    let o = common::run_bin([
        "register",
        "--model",
        sparse.to_str().unwrap(),
        "--reference",
        dir.path().join("ref").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--max-error=-1",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("--max-error"), "{err}");
    assert!(!out.exists());
}

/// Writes a pose table's posed frames as a TUM trajectory (timestamp = frame index).
fn write_tum(path: &Path, table: &PoseTable) {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for (i, p) in table.frames.iter().enumerate().filter_map(|(i, p)| p.as_ref().map(|p| (i, p))) {
        let w = p.cam_from_world.inverse();
        let q = w.rotation.quaternion();
        let t = w.translation;
        writeln!(f, "{i} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}", t.x, t.y, t.z, q.i, q.j, q.k, q.w)
            .unwrap();
    }
}

fn register_json(dir: &Path, reference: &Path, out: &str) -> serde_json::Value {
    let stdout = common::run_ok([
        "register",
        "--model",
        dir.join("sparse").to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--out",
        dir.join(out).to_str().unwrap(),
        "--num-frames",
        "420",
        "--json",
    ]);
    serde_json::from_str(&stdout).unwrap()
}

/// `--reference` takes every pose format: the reference as a TUM trajectory registers exactly
/// like the same poses as the npy pair; the truth as a COLMAP `sparse/` folder of one sub-model
/// registers every segment onto it; a `sparse/` folder of two sub-models is refused.
#[test]
fn tum_and_sparse_folder_references_register_like_the_npy_pair() {
    let dir = tempfile::tempdir().unwrap();
    let gt = setup(dir.path());
    let table = PoseTable::read_npy(&dir.path().join("ref")).unwrap();
    write_tum(&dir.path().join("ref.txt"), &table);
    let npy = register_json(dir.path(), &dir.path().join("ref"), "out_npy");
    let tum = register_json(dir.path(), &dir.path().join("ref.txt"), "out_tum");
    assert_eq!((npy["reference_kind"].as_str(), tum["reference_kind"].as_str()), (Some("npy"), Some("tum")));
    let (a, b) = (npy["submodels"].as_array().unwrap(), tum["submodels"].as_array().unwrap());
    assert_eq!(a.len(), 4);
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x["registered"], y["registered"], "{x}\n{y}");
        assert_eq!(x["num_common"], y["num_common"]);
        assert_eq!(x["num_inliers"], y["num_inliers"]);
        if x["registered"] == true {
            let (sx, sy) = (&x["world_from_model"]["scale"], &y["world_from_model"]["scale"]);
            assert!((sx.as_f64().unwrap() - sy.as_f64().unwrap()).abs() < 1e-9, "{sx} vs {sy}");
        }
    }
    assert_eq!(npy["frames_posed"], tum["frames_posed"]);

    // The truth as a sparse folder with one sub-model (images frame_%06d.jpg): every segment
    // with three or more frames registers (not 2, which holds two frames), on the truth.
    let truth = dir.path().join("truth_sparse");
    let world = vq3d_colmap::geometry::Sim3::identity();
    write_model_bin(&submodel(&gt, 0..400, &world), &truth.join("0")).unwrap();
    let r = register_json(dir.path(), &truth, "out_sparse");
    assert_eq!(r["reference_kind"], "colmap");
    let subs = r["submodels"].as_array().unwrap();
    let registered: Vec<&str> =
        subs.iter().filter(|s| s["registered"] == true).map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(registered, ["0", "1", "3"], "{r}");
    for k in registered {
        for im in read_model(&dir.path().join("out_sparse/models").join(k)).unwrap().images.values() {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            let (e, rot) = pose_error(&im.cam_from_world, &gt[f]);
            assert!(e < 1e-6 && rot < 1e-6, "model {k} frame {f}: {e} m {rot}°");
        }
    }
    write_model_bin(&submodel(&gt, 0..100, &world), &truth.join("1")).unwrap();
    let out = dir.path().join("out_two");
    let o = common::run_bin([
        "register",
        "--model",
        dir.path().join("sparse").to_str().unwrap(),
        "--reference",
        truth.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("2 sub-models") && err.contains("truth_sparse"), "{err}");
    assert!(!out.exists());
}
