//! Real images: the COLMAP reconstruction of the Matterport fixture (35 renders of a real scan,
//! `geo.txt` camera centres in metres) registered by `vq3d-colmap register` to `geo.txt`, and
//! by `colmap model_aligner --ref_is_gps 0 --robust_alignment 1 --robust_alignment_max_error
//! 0.1` on the same model. Both results are measured the same way here (mean camera-centre
//! error of every image listed in geo.txt, read back from each tool's output model), and
//! model_aligner's own reported figure is parsed too.

mod common;

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use nalgebra::Vector3;
use vq3d_colmap::colmap::model::{read_model, read_sparse};

fn geo(path: &Path) -> HashMap<String, Vector3<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let p: Vec<&str> = l.split_whitespace().collect();
            (p[0].to_string(), Vector3::new(p[1].parse().unwrap(), p[2].parse().unwrap(), p[3].parse().unwrap()))
        })
        .collect()
}

fn centre_errors(model: &Path, geo: &HashMap<String, Vector3<f64>>) -> Vec<f64> {
    let rec = read_model(model).unwrap();
    rec.images.values().filter_map(|im| geo.get(&im.name).map(|g| (im.cam_from_world.center() - g).norm())).collect()
}

#[test]
fn matterport_registered_at_least_as_well_as_model_aligner() {
    if !common::require_colmap("matterport_registered_at_least_as_well_as_model_aligner") {
        return;
    }
    let Some(fx) = common::fixtures("matterport_registered_at_least_as_well_as_model_aligner") else { return };
    let scan = fx.join("matterport/unict_3dscan_001");
    let geo_txt = scan.join("geo.txt");
    let ws = common::matterport_exhaustive(&fx);
    // The largest sub-model.
    let models = read_sparse(&ws.join("sparse")).unwrap();
    let (name, rec) = models.iter().max_by_key(|(_, r)| r.images.len()).unwrap();
    let model_dir = ws.join("sparse").join(name);
    eprintln!("model {name}: {} images, {} points", rec.images.len(), rec.points3d.len());
    let g = geo(&geo_txt);

    let tmp = tempfile::tempdir().unwrap();
    let aligned = tmp.path().join("aligned");
    std::fs::create_dir_all(&aligned).unwrap();
    let o = Command::new("colmap")
        .args(["model_aligner", "--input_path"])
        .arg(&model_dir)
        .arg("--output_path")
        .arg(&aligned)
        .arg("--ref_images_path")
        .arg(&geo_txt)
        .args(["--ref_is_gps", "0", "--robust_alignment", "1", "--robust_alignment_max_error", "0.1"])
        .output()
        .unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "model_aligner failed:\n{log}");
    // "Alignment error: 0.000774 (mean), 0.000631 (median)"
    let reported = log.lines().find_map(|l| {
        let i = l.find("Alignment error:")?;
        l[i + 16..].split_whitespace().next()?.parse::<f64>().ok()
    });
    let theirs = centre_errors(&aligned, &g);

    // Ours on the whole sparse folder (as a user runs it); the largest model lands in
    // OUT/models/<name>.
    let out = tmp.path().join("registered");
    let sparse = ws.join("sparse");
    let stdout = common::run_ok([
        "register",
        "--model",
        sparse.to_str().unwrap(),
        "--reference",
        geo_txt.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--max-error",
        "0.1",
    ]);
    eprintln!("{stdout}");
    let ours = centre_errors(&out.join("models").join(name), &g);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    eprintln!(
        "mean centre error over {} images: register {:.9} m, model_aligner {:.9} m (it reports {reported:?} m)",
        ours.len(),
        mean(&ours),
        mean(&theirs)
    );
    assert_eq!(ours.len(), theirs.len());
    assert!(ours.len() >= 30, "only {} images registered", ours.len());
    // At least as good (to floating-point noise, in case both end at the same fit).
    assert!(
        mean(&ours) <= mean(&theirs) * (1.0 + 1e-6) + 1e-9,
        "register {} > model_aligner {}",
        mean(&ours),
        mean(&theirs)
    );
    if let Some(r) = reported {
        assert!(mean(&ours) <= r * (1.0 + 1e-3) + 1e-6, "register {} > model_aligner's reported {r}", mean(&ours));
    }
}
