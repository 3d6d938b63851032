//! `vq3d-colmap compare` on synthetic trajectories with a known similarity and known noise:
//! the recovered transform, ATE against an independent closed-form Umeyama written here, per
//! sub-model alignment, the SVG plot (parsed), the per-frame CSV and bad input.

mod common;
mod register_support;

use std::io::Write;
use std::path::Path;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use register_support::*;
use vq3d_colmap::geometry::ransac::SplitMix64;
use vq3d_colmap::geometry::{Rigid3, Sim3};
use vq3d_colmap::poses::{FramePose, PoseTable};

/// Writes poses as a TUM trajectory (timestamp = frame index).
fn write_tum(path: &Path, poses: &[(usize, Rigid3)]) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    writeln!(f, "# timestamp tx ty tz qx qy qz qw").unwrap();
    for (i, p) in poses {
        let w = p.inverse();
        let q = w.rotation.quaternion();
        writeln!(
            f,
            "{i} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e} {:.17e}",
            w.translation.x, w.translation.y, w.translation.z, q.i, q.j, q.k, q.w
        )
        .unwrap();
    }
}

fn write_json(path: &Path, poses: &[Rigid3]) {
    let mut t = PoseTable::with_len(poses.len());
    for (i, p) in poses.iter().enumerate() {
        t.set(i, FramePose { cam_from_world: *p, good: true, source: "ground_truth".into() });
    }
    t.write_json(path).unwrap();
}

fn truth() -> Sim3 {
    Sim3 {
        scale: 0.37,
        rotation: UnitQuaternion::from_euler_angles(0.4, -1.1, 2.5),
        translation: Vector3::new(3.0, -7.0, 1.5),
    }
}

/// Moves a camera by a similarity `b_from_a` and perturbs its centre by `noise` (in B units).
fn moved(p: &Rigid3, s: &Sim3, noise: Vector3<f64>) -> Rigid3 {
    let q = p.rotation * s.rotation.inverse();
    let c = s.transform_point(&p.center()) + noise;
    Rigid3::new(q, -(q * c))
}

fn run_json(args: &[&str]) -> serde_json::Value {
    let out = common::run_ok(args);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}"))
}

/// Independent closed-form Umeyama (1991), written out here from the paper's equations.
fn umeyama_reference(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let n = src.len() as f64;
    let ms: Vector3<f64> = src.iter().sum::<Vector3<f64>>() / n;
    let md: Vector3<f64> = dst.iter().sum::<Vector3<f64>>() / n;
    let mut sigma = Matrix3::zeros();
    let mut var = 0.0;
    for (s, d) in src.iter().zip(dst) {
        sigma += (d - md) * (s - ms).transpose() / n;
        var += (s - ms).norm_squared() / n;
    }
    let svd = sigma.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut sd = Matrix3::identity();
    if sigma.determinant() < 0.0 {
        sd[(2, 2)] = -1.0; // singular values come sorted in decreasing order
    }
    let r = u * sd * vt;
    let c = (Matrix3::from_diagonal(&svd.singular_values) * sd).trace() / var;
    let t = md - c * r * ms;
    (c, r, t)
}

#[test]
fn known_similarity_is_recovered_and_ate_matches_injected_noise() {
    let dir = tempfile::tempdir().unwrap();
    let gt = trajectory(3000, 71);
    let s = truth();
    write_json(&dir.path().join("a.json"), &gt);
    // Exact: B = S(A).
    let exact: Vec<_> = gt.iter().enumerate().map(|(i, p)| (i, moved(p, &s, Vector3::zeros()))).collect();
    write_tum(&dir.path().join("b_exact.txt"), &exact);
    let r = run_json(&[
        "compare",
        dir.path().join("a.json").to_str().unwrap(),
        dir.path().join("b_exact.txt").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(r["posed_in_both"], 3000);
    assert_eq!(r["matched_by"], "frame");
    let al = &r["alignment"]["a_from_b"];
    let inv = s.inverse();
    let scale = al["scale"].as_f64().unwrap();
    let q: Vec<f64> = al["rotation_wxyz"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    let t: Vec<f64> = al["translation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    eprintln!(
        "exact: scale error {:.2e}, rotation error {:.2e} rad, translation error {:.2e}, ATE RMSE {:.2e}",
        (scale - inv.scale).abs(),
        rot.angle_to(&inv.rotation),
        (Vector3::new(t[0], t[1], t[2]) - inv.translation).norm(),
        r["ate"]["rmse"].as_f64().unwrap()
    );
    assert!((scale - inv.scale).abs() < 1e-6);
    assert!(rot.angle_to(&inv.rotation) < 1e-6);
    assert!((Vector3::new(t[0], t[1], t[2]) - inv.translation).norm() < 1e-6);
    assert!(r["ate"]["rmse"].as_f64().unwrap() < 1e-6);
    assert!(r["rotation_error_deg"]["max"].as_f64().unwrap() < 1e-6);
    assert!(r["rpe"]["translation"]["max"].as_f64().unwrap() < 1e-6);

    // Noisy: 2 cm (A units) per axis on every centre.
    let mut rng = SplitMix64::new(72);
    let sigma_a = 0.02;
    let mut injected = Vec::new();
    let noisy: Vec<_> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let n = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma_a;
            injected.push(n.norm());
            (i, moved(p, &s, n * s.scale))
        })
        .collect();
    let b = dir.path().join("b_noisy.txt");
    write_tum(&b, &noisy);
    let r = run_json(&["compare", dir.path().join("a.json").to_str().unwrap(), b.to_str().unwrap(), "--json"]);
    let ate = r["ate"]["rmse"].as_f64().unwrap();
    let inj = rms(&injected);
    eprintln!("noisy: injected RMSE {inj:.6}, reported ATE RMSE {ate:.6} ({:+.3}%)", (ate / inj - 1.0) * 100.0);
    assert!((ate / inj - 1.0).abs() < 0.01, "ATE {ate} vs injected {inj}");

    // Against the independent Umeyama: same transform, same ATE.
    let a_c: Vec<_> = gt.iter().map(|p| p.center()).collect();
    let b_c: Vec<_> = noisy.iter().map(|(_, p)| p.center()).collect();
    let (c, rr, tt) = umeyama_reference(&b_c, &a_c);
    let errs: Vec<f64> = a_c.iter().zip(&b_c).map(|(a, b)| (c * rr * b + tt - a).norm()).collect();
    let ref_ate = rms(&errs);
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    eprintln!("independent Umeyama: ATE RMSE {ref_ate:.9}, tool {ate:.9}; mean {mean:.9} vs {}", r["ate"]["mean"]);
    assert!((ate - ref_ate).abs() < 1e-9 * ref_ate.max(1.0));
    assert!((r["ate"]["mean"].as_f64().unwrap() - mean).abs() < 1e-9);
    assert!((r["alignment"]["a_from_b"]["scale"].as_f64().unwrap() - c).abs() < 1e-9);
    // se3 cannot absorb the scale: far worse.
    let r3 = run_json(&[
        "compare",
        dir.path().join("a.json").to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
        "--align",
        "se3",
    ]);
    assert!(r3["ate"]["rmse"].as_f64().unwrap() > 10.0 * ate);
    assert_eq!(r3["alignment"]["a_from_b"]["scale"], 1.0);
}

#[test]
fn submodels_plot_csv_and_models() {
    let dir = tempfile::tempdir().unwrap();
    let gt = trajectory(500, 81);
    write_json(&dir.path().join("gt.json"), &gt);
    let (models, _) = submodels(&gt, &[240], &[0.5, 2.0], 82);
    for (name, rec) in &models {
        vq3d_colmap::colmap::model::write_model_bin(rec, &dir.path().join("sparse").join(name)).unwrap();
    }
    let svg = dir.path().join("plot.svg");
    let csv = dir.path().join("frames.csv");
    let r = run_json(&[
        "compare",
        dir.path().join("gt.json").to_str().unwrap(),
        dir.path().join("sparse").to_str().unwrap(),
        "--json",
        "--plot",
        svg.to_str().unwrap(),
        "--per-frame",
        csv.to_str().unwrap(),
        "--delta",
        "5",
    ]);
    let groups = r["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2);
    for (g, scale) in groups.iter().zip([0.5, 2.0]) {
        assert!((g["alignment"]["a_from_b"]["scale"].as_f64().unwrap() * scale - 1.0).abs() < 1e-9);
        assert!(g["ate"]["rmse"].as_f64().unwrap() < 1e-9);
        assert_eq!(g["rpe"]["delta"], 5);
    }
    assert_eq!(r["posed_in_both"], 500);
    assert_eq!(r["b"]["submodels"].as_array().unwrap().len(), 2);
    assert_eq!(r["rpe"]["pairs"], 500 - 2 * 5);
    // CSV: a header and one row per matched frame.
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 501);
    assert!(text.starts_with("name,frame,a_submodel,b_submodel,aligned,inlier,position_error,rotation_error_deg"));
    // The SVG parses and shows both trajectories.
    let xml = std::fs::read_to_string(&svg).unwrap();
    let doc = roxmltree::Document::parse(&xml).expect("valid XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "svg");
    let class = |c: &str| doc.descendants().filter(|n| n.attribute("class") == Some(c)).count();
    assert_eq!(class("traj-a"), 1);
    assert_eq!(class("traj-b"), 2, "one B polyline per sub-model");
    assert_eq!(class("frame-b"), 500);
    let a_line = doc.descendants().find(|n| n.attribute("class") == Some("traj-a")).unwrap();
    assert_eq!(a_line.attribute("points").unwrap().split_whitespace().count(), 500);
    for id in ["trajectory-a", "trajectory-b", "scale-bar", "legend"] {
        assert!(doc.descendants().any(|n| n.attribute("id") == Some(id)), "missing #{id}");
    }
    // Both sides models: points and mean reprojection error reported.
    let r = run_json(&[
        "compare",
        dir.path().join("sparse/0").to_str().unwrap(),
        dir.path().join("sparse").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(r["matched_by"], "name");
    assert_eq!(r["posed_in_both"], 240);
    assert_eq!(r["only_in_b"], 260);
    assert_eq!(r["a"]["points3d"], 20);
    assert_eq!(r["b"]["points3d"], 40);
}

#[test]
fn robust_alignment_ignores_outliers() {
    let dir = tempfile::tempdir().unwrap();
    let gt = trajectory(400, 91);
    write_json(&dir.path().join("a.json"), &gt);
    let s = truth();
    let mut rng = SplitMix64::new(92);
    let b: Vec<_> = gt
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let off = if i % 5 == 0 {
                Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 3.0
            } else {
                Vector3::zeros()
            };
            (i, moved(p, &s, off * s.scale))
        })
        .collect();
    write_tum(&dir.path().join("b.txt"), &b);
    let plain = run_json(&[
        "compare",
        dir.path().join("a.json").to_str().unwrap(),
        dir.path().join("b.txt").to_str().unwrap(),
        "--json",
    ]);
    let robust = run_json(&[
        "compare",
        dir.path().join("a.json").to_str().unwrap(),
        dir.path().join("b.txt").to_str().unwrap(),
        "--json",
        "--max-error",
        "0.05",
    ]);
    assert_eq!(robust["alignment"]["inliers"], 320);
    assert!(robust["ate_inliers"]["rmse"].as_f64().unwrap() < 1e-6);
    assert!((robust["alignment"]["a_from_b"]["scale"].as_f64().unwrap() - 1.0 / 0.37).abs() < 1e-6);
    assert!(plain["ate"]["median"].as_f64().unwrap() > 0.01);
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.txt");
    std::fs::write(&a, "0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n").unwrap();
    let o = common::run_bin(["compare", a.to_str().unwrap(), a.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("a.txt") && err.contains("line 2") && err.contains("TUM"), "{err}");
    assert!(!err.contains("panicked"));
    let o = common::run_bin(["compare", dir.path().join("missing").to_str().unwrap(), a.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("missing"));
    // No common frames.
    let b = dir.path().join("b.txt");
    std::fs::write(&a, "0 0 0 0 0 0 0 1\n").unwrap();
    std::fs::write(&b, "5 0 0 0 0 0 0 1\n").unwrap();
    let plot = dir.path().join("p.svg");
    let o = common::run_bin(["compare", a.to_str().unwrap(), b.to_str().unwrap(), "--plot", plot.to_str().unwrap()]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no frame is posed in both"));
    assert!(!plot.exists());
}

/// Writes camera centres as `name X Y Z` lines (frame index in the name).
fn write_centres(path: &Path, poses: &[(usize, Rigid3)]) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    writeln!(f, "# name X Y Z").unwrap();
    for (i, p) in poses {
        let c = p.center();
        writeln!(f, "frame_{i:06}.jpg {:.17e} {:.17e} {:.17e}", c.x, c.y, c.z).unwrap();
    }
}

/// Centre lists (`register`'s centres-only reference) are a side like any other: matched by the
/// frame in their names, aligned on centres, with rotation errors and RPE left out (no pair has
/// rotations on both sides), in either position.
#[test]
fn centre_lists_compare_on_centres_only() {
    let dir = tempfile::tempdir().unwrap();
    let gt = trajectory(400, 81);
    let s = truth();
    write_json(&dir.path().join("a.json"), &gt);
    let b: Vec<_> = gt.iter().enumerate().map(|(i, p)| (i, moved(p, &s, Vector3::zeros()))).collect();
    write_centres(&dir.path().join("b.txt"), &b[..300]);
    let (a, bp) = (dir.path().join("a.json"), dir.path().join("b.txt"));
    for (x, y) in [(&a, &bp), (&bp, &a)] {
        let r = run_json(&["compare", x.to_str().unwrap(), y.to_str().unwrap(), "--json"]);
        assert_eq!(r["posed_in_both"], 300, "{r}");
        assert_eq!(r["matched_by"], "frame");
        let kinds = [r["a"]["kind"].as_str().unwrap(), r["b"]["kind"].as_str().unwrap()];
        assert!(kinds.contains(&"centers") && kinds.contains(&"poses-json"), "{kinds:?}");
        assert_eq!(r["ate"]["count"], 300);
        assert!(r["ate"]["rmse"].as_f64().unwrap() < 1e-6, "{r}");
        assert_eq!(r["rotation_error_deg"]["count"], 0);
        assert_eq!(r["rpe"]["pairs"], 0);
    }
    let r = run_json(&["compare", a.to_str().unwrap(), bp.to_str().unwrap(), "--json"]);
    let scale = r["alignment"]["a_from_b"]["scale"].as_f64().unwrap();
    assert!((scale - 1.0 / s.scale).abs() < 1e-6, "{scale}");
    // A malformed centre line names the file and the line.
    std::fs::write(&bp, "frame_000001.jpg 1 2 3\nframe_000002.jpg 1 2\n").unwrap();
    let o = common::run_bin(["compare", a.to_str().unwrap(), bp.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("b.txt") && err.contains("line 2") && err.contains("name X Y Z"),
        "{err}"
    );
}

/// Copies a workspace's files so that `reconstruct` can run again in the copy.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// `reconstruct` of the clip's images into `ws` (the cached `fast` workspace) with
/// `--ground-truth truth`, as JSON; every COLMAP stage must be reused.
fn reconstruct_with_truth(clip: &Path, ws: &Path, truth: &Path) -> Result<serde_json::Value, String> {
    let images = clip.join("images");
    let args = [
        "reconstruct",
        "--engine",
        "colmap",
        "--images",
        images.to_str().unwrap(),
        "--workspace",
        ws.to_str().unwrap(),
    ];
    let more = ["--ground-truth", truth.to_str().unwrap(), "--no-progress", "--json"];
    let o = common::run_bin(args.iter().chain(common::CLIP60_FAST_ARGS).chain(&more));
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(r["stages"].as_array().unwrap().iter().all(|s| s["reused"] == true), "a COLMAP stage ran: {r}");
    Ok(r)
}

/// The reconstruct issue's accuracy figure three ways on the cached `fast` reconstruction of the
/// canonical 60-frame clip (no COLMAP stage runs here: the rerun with `--ground-truth` reuses
/// every stage): `reconstruct`'s own `report.json` `ground_truth.centre_rmse` (each sub-model
/// aligned to `gt/sparse/0` by a similarity, reconstruction → truth, RMSE pooled over all frames,
/// metres), the same computed here from `gt/poses.json` as tests/reconstruct_colmap.rs does,
/// and `compare … --align sim3 --json`'s ATE RMSE.
///
/// `compare A B` aligns B into A and measures in A's units, so `compare CLIP/gt/sparse/0
/// WS/sparse` is the same definition (truth ← reconstruction, metres) and must agree to 1e-6
/// relative. `compare WS/sparse CLIP/gt/sparse/0` measures in the reconstruction's arbitrary
/// units after the reverse fit (truth → reconstruction): divided by that fit's scale it is in
/// metres, and agrees to 1e-3 (Umeyama's least squares is not symmetric, so the reverse fit is
/// not exactly the inverse of the forward one).
#[test]
fn reconstruction_vs_ground_truth_agrees_with_reconstructs_own_figure() {
    if !common::require_colmap("reconstruction_vs_ground_truth") {
        return;
    }
    let clip = common::clip60();
    let cached = common::clip60_fast();
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    copy_dir(&cached, &ws);
    let gt_model = clip.join("gt/sparse/0");
    let r = reconstruct_with_truth(&clip, &ws, &gt_model).unwrap();
    let on_disk: serde_json::Value = serde_json::from_slice(&std::fs::read(ws.join("report.json")).unwrap()).unwrap();
    assert_eq!(on_disk["ground_truth"], r["ground_truth"]);
    let g = &r["ground_truth"];
    let own = g["centre_rmse"].as_f64().unwrap();
    let matched = g["matched"].as_u64().unwrap() as usize;
    assert_eq!(g["alignment"], "sim3 per sub-model");
    assert!(matched >= 57, "{g}");

    // The figure as tests/reconstruct_colmap.rs computes it (gt/poses.json, frame from name).
    let gt = PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let (mut sq, mut count) = (0.0, 0usize);
    // What the reconstruction-first fit must give, in metres: Umeyama's residual is not symmetric,
    // but exactly e_rev / s_rev = e_fwd / ρ per sub-model, with ρ² = 1 − e_fwd² / σ²_truth
    // (σ²_truth: mean squared spread of the true centres about their mean).
    let mut sq_reverse_expected = 0.0;
    let sparse = vq3d_colmap::colmap::model::read_sparse(&ws.join("sparse")).unwrap();
    for (_, rec) in &sparse {
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for im in rec.images.values() {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            src.push(im.cam_from_world.center());
            dst.push(gt.pose(f, false).unwrap().center());
        }
        let (s, rot, t) = umeyama_reference(&src, &dst);
        let mut sq_group = 0.0;
        for (p, q) in src.iter().zip(&dst) {
            sq_group += (s * rot * p + t - q).norm_squared();
        }
        let k = src.len() as f64;
        let mean = dst.iter().sum::<Vector3<f64>>() / k;
        let spread = dst.iter().map(|q| (q - mean).norm_squared()).sum::<f64>() / k;
        let rho_sq = 1.0 - sq_group / k / spread;
        sq_reverse_expected += sq_group / rho_sq;
        sq += sq_group;
        count += src.len();
    }
    let test_rmse = (sq / count as f64).sqrt();
    assert_eq!(count, matched);
    assert!((test_rmse - own).abs() <= 1e-6 * own, "report {own} vs test {test_rmse}");

    // compare, truth first: the same definition.
    let c = run_json(&[
        "compare",
        gt_model.to_str().unwrap(),
        ws.join("sparse").to_str().unwrap(),
        "--align",
        "sim3",
        "--json",
    ]);
    let ate = c["ate"]["rmse"].as_f64().unwrap();
    assert_eq!(c["posed_in_both"].as_u64().unwrap() as usize, matched, "{c}");
    assert_eq!(c["ate"]["count"].as_u64().unwrap() as usize, matched);
    assert!((ate - own).abs() <= 1e-6 * own, "compare ATE {ate} vs reconstruct's {own}");

    // compare, reconstruction first (units of the reconstruction): per sub-model ÷ its scale.
    let c = run_json(&[
        "compare",
        ws.join("sparse").to_str().unwrap(),
        gt_model.to_str().unwrap(),
        "--align",
        "sim3",
        "--json",
    ]);
    let (mut sq_m, mut n) = (0.0, 0usize);
    for grp in c["groups"].as_array().unwrap() {
        let scale = grp["alignment"]["a_from_b"]["scale"].as_f64().unwrap();
        let k = grp["ate"]["count"].as_u64().unwrap() as usize;
        let rmse_m = grp["ate"]["rmse"].as_f64().unwrap() / scale;
        sq_m += rmse_m * rmse_m * k as f64;
        n += k;
    }
    assert_eq!(n, matched);
    let reverse_m = (sq_m / n as f64).sqrt();
    let reverse_expected = (sq_reverse_expected / count as f64).sqrt();
    println!(
        "clip60 fast vs ground truth over {matched} frames: reconstruct {own:.9} m ({:.4}% of the {:.3} m path), \
         test {test_rmse:.9} m, compare truth-first {ate:.9} m (rel. diff {:.1e}), compare reconstruction-first \
         {:.9} units = {reverse_m:.9} m (expected {reverse_expected:.9} m from ρ, rel. diff {:.1e})",
        100.0 * g["centre_rmse_fraction_of_path"].as_f64().unwrap(),
        g["path_length"].as_f64().unwrap(),
        (ate - own).abs() / own,
        c["ate"]["rmse"].as_f64().unwrap(),
        (reverse_m - reverse_expected).abs() / reverse_expected
    );
    assert!(
        (reverse_m - reverse_expected).abs() <= 1e-6 * reverse_expected,
        "reverse compare {reverse_m} m vs {reverse_expected} m expected from reconstruct's {own} m"
    );
}

/// `reconstruct --ground-truth` takes every pose format: the cached `fast` reconstruction of
/// the 60-frame clip, rerun (every COLMAP stage reused) with the clip's truth as our poses JSON,
/// as the `gt/sparse` folder of its one sub-model, as a TUM trajectory and as a centre list,
/// gives the same figure each time; a `sparse/` folder of two sub-models is refused.
#[test]
fn ground_truth_in_every_pose_format_gives_the_same_figure() {
    if !common::require_colmap("ground_truth_in_every_pose_format") {
        return;
    }
    let clip = common::clip60();
    let cached = common::clip60_fast();
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    copy_dir(&cached, &ws);
    let gt = PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let posed: Vec<(usize, Rigid3)> = (0..gt.len()).filter_map(|f| gt.pose(f, false).map(|p| (f, *p))).collect();
    write_tum(&dir.path().join("gt_tum.txt"), &posed);
    write_centres(&dir.path().join("gt_centres.txt"), &posed);
    let run = |truth: &Path| reconstruct_with_truth(&clip, &ws, truth).map(|r| r["ground_truth"].clone());
    let base = run(&clip.join("gt/poses.json")).unwrap();
    let rmse = base["centre_rmse"].as_f64().unwrap();
    assert!(base["matched"].as_u64().unwrap() >= 57, "{base}");
    for truth in [clip.join("gt/sparse"), dir.path().join("gt_tum.txt"), dir.path().join("gt_centres.txt")] {
        let g = run(&truth).unwrap();
        assert_eq!(g["matched"], base["matched"], "{}: {g}", truth.display());
        assert_eq!(g["unmatched"], base["unmatched"], "{}: {g}", truth.display());
        let r = g["centre_rmse"].as_f64().unwrap();
        assert!((r - rmse).abs() <= 1e-9 * rmse, "{}: {r} vs {rmse}", truth.display());
    }
    // Two sub-models are two frames: refused, naming them, before any stage runs.
    let two = dir.path().join("two");
    copy_dir(&clip.join("gt/sparse/0"), &two.join("0"));
    copy_dir(&clip.join("gt/sparse/0"), &two.join("1"));
    let e = run(&two).unwrap_err();
    assert!(e.contains("--ground-truth") && e.contains("2 sub-models") && e.contains("one world frame"), "{e}");
}
