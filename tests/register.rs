//! Registration on synthetic sub-models built from a ground-truth trajectory (no COLMAP): each
//! segment of the walk is moved into its own random similarity frame, and the reference poses
//! are the truth with Ego4D-like coverage, noise and outliers.

mod register_support;

use register_support::*;
use vq3d_colmap::geometry::ransac::SplitMix64;
use vq3d_colmap::poses::FramePose;
use vq3d_colmap::poses::PoseTable;
use vq3d_colmap::register::{
    FrameIndex, Method, Prefer, Reference, ReferenceFilter, ReferenceKind, RegisterOptions, Registration, register,
};

fn reference_of(table: &PoseTable) -> Reference {
    Reference::from_table(table, ReferenceKind::PosesJson, std::path::Path::new("reference.json"))
}

/// Errors of every frame posed from a sub-model against the truth.
fn colmap_frame_errors(reg: &Registration, gt: &[vq3d_colmap::geometry::Rigid3]) -> (Vec<f64>, Vec<f64>) {
    let mut pos = Vec::new();
    let mut rot = Vec::new();
    for (f, p) in reg.poses.frames.iter().enumerate() {
        if let Some(p) = p.as_ref().filter(|p| p.source.starts_with("submodel:")) {
            let (e, r) = pose_error(&p.cam_from_world, &gt[f]);
            pos.push(e);
            rot.push(r);
        }
    }
    (pos, rot)
}

/// Errors of a sub-model's estimated transform over *all* its frames (registered or not).
fn submodel_rmse(
    reg: &Registration,
    k: usize,
    models: &[(String, vq3d_colmap::colmap::model::Reconstruction)],
    gt: &[vq3d_colmap::geometry::Rigid3],
) -> f64 {
    let s = reg.submodels[k].world_from_model.expect("a transform");
    let errs: Vec<f64> = models[k]
        .1
        .images
        .values()
        .map(|im| {
            let f = vq3d_colmap::poses::frame_index_from_name(&im.name).unwrap();
            pose_error(&s.transform_cam_from(&im.cam_from_world), &gt[f]).0
        })
        .collect();
    rms(&errs)
}

#[test]
fn exact_reference_registers_every_submodel() {
    let gt = trajectory(600, 1);
    let (models, _) = submodels(&gt, &[150, 320, 470], &[0.3, 1.0, 4.0, 0.08], 2);
    let spec = RefSpec { coverage: 0.15, run_len: (5, 20), noise_m: 0.0, noise_deg: 0.0, outliers: 0.0 };
    let (table, _) = reference(&gt, &spec, 3);
    let reference = reference_of(&table);
    for method in [Method::Sim3, Method::RigidRotavg, Method::BestFrame] {
        let opts = RegisterOptions { method, ..Default::default() };
        let reg = register(&models, &reference, &FrameIndex::new(), &opts).unwrap();
        if method != Method::Sim3 {
            // No scale: only the scale-1 sub-model can be right.
            assert!(reg.submodels[1].registered, "{method:?}: {:?}", reg.submodels[1].reason);
            continue;
        }
        for m in &reg.submodels {
            assert!(m.registered, "sub-model {} unregistered: {:?}", m.name, m.reason);
            assert_eq!(m.num_inliers, m.num_common);
        }
        let (pos, rot) = colmap_frame_errors(&reg, &gt);
        let max_pos = pos.iter().cloned().fold(0.0, f64::max);
        let max_rot = rot.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "exact reference, sim3: {} frames from COLMAP, max position error {max_pos:.2e} m, max rotation error {max_rot:.2e}°",
            pos.len()
        );
        assert_eq!(pos.len() + reg.frames_from_reference, 600);
        assert!(max_pos <= 0.02, "{max_pos}");
        assert!(max_rot <= 0.5, "{max_rot}");
        let scales: Vec<f64> = reg.submodels.iter().map(|m| m.world_from_model.unwrap().scale).collect();
        for (s, truth) in scales.iter().zip([0.3, 1.0, 4.0, 0.08]) {
            assert!((s * truth - 1.0).abs() < 1e-6, "scale {s} for a model at {truth}");
        }
    }
}

#[test]
fn realistic_reference_sim3_within_10cm_and_rigid_rotavg_worse_at_another_scale() {
    let gt = trajectory(1200, 11);
    // Sub-model 2 is at a very different scale from the world (COLMAP's is arbitrary).
    let scales = [1.0, 1.0, 2.5, 1.0];
    let (mut models, sims) = submodels(&gt, &[300, 620, 900], &scales, 12);
    // COLMAP itself is not perfect: 3 mm of noise (world units) on every model pose.
    let mut rng = SplitMix64::new(99);
    for ((_, rec), s) in models.iter_mut().zip(&sims) {
        for im in rec.images.values_mut() {
            let world = s.inverse().transform_cam_from(&im.cam_from_world);
            im.cam_from_world = s.transform_cam_from(&perturb(&world, &mut rng, 0.003, 0.1));
        }
    }
    let spec = RefSpec { coverage: 0.15, run_len: (5, 25), noise_m: 0.05, noise_deg: 1.0, outliers: 0.2 };
    let (table, kinds) = reference(&gt, &spec, 13);
    let n_out = kinds.values().filter(|o| **o).count();
    eprintln!("reference: {} of 1200 frames, {} gross outliers", kinds.len(), n_out);
    let reference = reference_of(&table);

    let sim = register(&models, &reference, &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    for m in &sim.submodels {
        assert!(m.registered, "sim3: sub-model {} unregistered: {:?}", m.name, m.reason);
    }
    let (pos, rot) = colmap_frame_errors(&sim, &gt);
    let sim_rmse = rms(&pos);
    let rot_med = vq3d_colmap::geometry::robust::median(&rot).unwrap();
    eprintln!(
        "sim3: {} frames from COLMAP, position RMSE {sim_rmse:.4} m, median rotation error {rot_med:.3}°",
        pos.len()
    );
    assert!(sim_rmse <= 0.10, "sim3 RMSE {sim_rmse}");
    // No outlier may be counted as an inlier.
    for m in &sim.submodels {
        for c in m.common_frames.iter().filter(|c| c.inlier) {
            assert!(!kinds[&c.frame.unwrap()], "outlier frame {:?} accepted in {}", c.frame, m.name);
        }
    }

    let rr = register(
        &models,
        &reference,
        &FrameIndex::new(),
        &RegisterOptions { method: Method::RigidRotavg, ..Default::default() },
    )
    .unwrap();
    let bf = register(
        &models,
        &reference,
        &FrameIndex::new(),
        &RegisterOptions { method: Method::BestFrame, ..Default::default() },
    )
    .unwrap();
    for (k, scale) in scales.iter().enumerate() {
        eprintln!(
            "sub-model {k} (scale {}): RMSE over all its frames sim3 {:.4} m, rigid-rotavg {:.4} m{}, best-frame {:.4} m{}",
            scale,
            submodel_rmse(&sim, k, &models, &gt),
            submodel_rmse(&rr, k, &models, &gt),
            if rr.submodels[k].registered { "" } else { " (unregistered)" },
            submodel_rmse(&bf, k, &models, &gt),
            if bf.submodels[k].registered { "" } else { " (unregistered)" },
        );
    }
    for m in &sim.submodels {
        eprintln!(
            "  sim3 {}: common {} inliers {} scale {:.4} pos rmse {:?} rot median {:?}",
            m.name,
            m.num_common,
            m.num_inliers,
            m.world_from_model.unwrap().scale,
            m.position_residual_m.rmse,
            m.rotation_residual_deg.median
        );
    }
    for (k, s) in sims.iter().enumerate() {
        eprintln!("  true scale {}: {:.4}", k, 1.0 / s.scale);
    }
    let sim_k2 = submodel_rmse(&sim, 2, &models, &gt);
    let rr_k2 = submodel_rmse(&rr, 2, &models, &gt);
    assert!(sim_k2 <= 0.10);
    // Without scale the other-scale sub-model is off by metres (measurably worse: > 5× and > 0.5 m).
    assert!(rr_k2 > 5.0 * sim_k2 && rr_k2 > 0.5, "rigid-rotavg {rr_k2} vs sim3 {sim_k2}");
    assert!(
        rr.submodels[2].position_residual_all_m.rmse.unwrap() > sim.submodels[2].position_residual_all_m.rmse.unwrap()
    );
}

#[test]
fn two_common_frames_are_unregistered_not_guessed() {
    let gt = trajectory(300, 5);
    let (models, _) = submodels(&gt, &[100, 200], &[1.0, 0.5, 2.0], 6);
    let mut table = PoseTable::with_len(300);
    // Plenty for sub-models 0 and 2, exactly two frames in sub-model 1.
    for f in (0..100).step_by(7).chain((200..300).step_by(7)).chain([120, 170]) {
        table.set(f, FramePose { cam_from_world: gt[f], good: true, source: "reference".into() });
    }
    let reference = reference_of(&table);
    for method in [Method::Sim3, Method::RigidRotavg, Method::BestFrame] {
        let reg = register(&models, &reference, &FrameIndex::new(), &RegisterOptions { method, ..Default::default() })
            .unwrap();
        let m1 = &reg.submodels[1];
        assert_eq!(m1.num_common, 2);
        assert!(!m1.registered);
        assert!(m1.world_from_model.is_none());
        assert!(m1.reason.as_deref().unwrap().contains("only 2 common frame"), "{:?}", m1.reason);
        assert_eq!(m1.frames_posed, 0);
        // None of its frames is posed (except the two reference frames).
        for f in 100..200 {
            let p = reg.poses.get(f);
            assert!(p.is_none() || p.unwrap().source == "reference", "frame {f}: {:?}", p.map(|p| &p.source));
        }
    }
}

#[test]
fn collinear_common_centres_are_degenerate_without_rotations() {
    let gt: Vec<_> = (0..60)
        .map(|i| {
            let c = nalgebra::Vector3::new(i as f64 * 0.05, 0.0, 1.5);
            let q = nalgebra::UnitQuaternion::from_euler_angles(0.1 * (i as f64).sin(), 0.2, 0.3);
            vq3d_colmap::geometry::Rigid3::new(q, -(q * c))
        })
        .collect();
    let (models, _) = submodels(&gt, &[], &[0.7], 8);
    // Centres only: the rotation about the line is not determined.
    let named: Vec<_> = (0..60)
        .step_by(5)
        .map(|f| {
            (format!("frame_{f:06}.jpg"), vq3d_colmap::register::RefPose::named("", gt[f].center(), None, "centers"))
        })
        .collect();
    let centres =
        Reference::from_named(named, ReferenceKind::Centers, std::path::Path::new("geo.txt"), &FrameIndex::new());
    let reg = register(&models, &centres, &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    assert!(!reg.submodels[0].registered);
    let r = reg.submodels[0].reason.as_deref().unwrap();
    assert!(r.contains("degenerate") && r.contains("collinear"), "{r}");
    assert_eq!(reg.frames_from_colmap, 0);
    // With reference rotations the same walk is determined (rotation from the rotations).
    let mut table = PoseTable::with_len(60);
    for f in (0..60).step_by(5) {
        table.set(f, FramePose { cam_from_world: gt[f], good: true, source: "reference".into() });
    }
    let reg = register(&models, &reference_of(&table), &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    assert!(reg.submodels[0].registered, "{:?}", reg.submodels[0].reason);
    let (pos, rot) = colmap_frame_errors(&reg, &gt);
    assert!(pos.iter().all(|e| *e < 1e-6) && rot.iter().all(|r| *r < 1e-6));
}

#[test]
fn reference_filter_and_prefer() {
    let gt = trajectory(200, 21);
    let (models, _) = submodels(&gt, &[], &[1.7], 22);
    let mut table = PoseTable::with_len(200);
    let mut rng = SplitMix64::new(5);
    for f in (0..200).step_by(4) {
        // Odd multiples are "bad" per the reference's filter and 30 cm off.
        let bad = (f / 4) % 2 == 1;
        let p = if bad { perturb(&gt[f], &mut rng, 0.3, 0.0) } else { gt[f] };
        table.set(f, FramePose { cam_from_world: p, good: !bad, source: "reference".into() });
    }
    let reference = reference_of(&table);
    let good = register(&models, &reference, &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    assert_eq!(good.num_reference_used, 25);
    assert_eq!(good.submodels[0].num_common, 25);
    // Bad reference frames are replaced by COLMAP; good ones are kept.
    assert_eq!(good.frames_from_reference, 25);
    assert_eq!(good.frames_from_colmap, 175);
    assert_eq!(good.poses.get(4).unwrap().source, "submodel:0");
    assert_eq!(good.poses.get(0).unwrap().source, "reference");
    let all = register(
        &models,
        &reference,
        &FrameIndex::new(),
        &RegisterOptions { reference_filter: ReferenceFilter::All, ..Default::default() },
    )
    .unwrap();
    assert_eq!(all.submodels[0].num_common, 50);
    assert_eq!(all.frames_from_reference, 50);
    assert!(all.poses.get(4).unwrap().good);
    let colmap = register(
        &models,
        &reference,
        &FrameIndex::new(),
        &RegisterOptions { prefer: Prefer::Colmap, ..Default::default() },
    )
    .unwrap();
    assert_eq!(colmap.frames_from_colmap, 200);
    assert_eq!(colmap.frames_from_reference, 0);
    let (e, r) = pose_error(&colmap.poses.get(0).unwrap().cam_from_world, &gt[0]);
    assert!(e < 1e-6 && r < 1e-6);
}

#[test]
fn centres_only_reference_skips_rotations() {
    let gt = trajectory(150, 31);
    let (models, _) = submodels(&gt, &[], &[3.0], 32);
    let named: Vec<_> = (0..150)
        .step_by(3)
        .map(|f| {
            (format!("frame_{f:06}.jpg"), vq3d_colmap::register::RefPose::named("", gt[f].center(), None, "centers"))
        })
        .collect();
    let reference =
        Reference::from_named(named, ReferenceKind::Centers, std::path::Path::new("geo.txt"), &FrameIndex::new());
    assert!(!reference.has_rotations());
    let reg = register(&models, &reference, &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    assert!(reg.submodels[0].registered);
    assert_eq!(reg.submodels[0].rotation_residual_deg.count, 0);
    assert_eq!(reg.frames_from_colmap, 150);
    let (pos, rot) = colmap_frame_errors(&reg, &gt);
    assert!(pos.iter().all(|e| *e < 1e-6) && rot.iter().all(|r| *r < 1e-6));
    let e = register(
        &models,
        &reference,
        &FrameIndex::new(),
        &RegisterOptions { method: Method::RigidRotavg, ..Default::default() },
    )
    .unwrap_err();
    assert!(e.to_string().contains("needs reference rotations"), "{e}");
}

#[test]
fn rotation_check_rejects_frames_with_wrong_rotation() {
    let gt = trajectory(300, 41);
    let (models, _) = submodels(&gt, &[], &[0.5], 42);
    let mut table = PoseTable::with_len(300);
    let mut flipped = Vec::new();
    for f in (0..300).step_by(5) {
        let mut p = gt[f];
        if f % 25 == 0 {
            // Right centre, rotation off by 40°.
            let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 40f64.to_radians()) * p.rotation;
            p = vq3d_colmap::geometry::Rigid3::new(q, -(q * gt[f].center()));
            flipped.push(f);
        }
        table.set(f, FramePose { cam_from_world: p, good: true, source: "reference".into() });
    }
    let reg = register(&models, &reference_of(&table), &FrameIndex::new(), &RegisterOptions::default()).unwrap();
    let m = &reg.submodels[0];
    assert!(m.registered);
    assert_eq!(m.num_rotation_rejected, flipped.len());
    assert_eq!(m.num_inliers, 60 - flipped.len());
    for c in &m.common_frames {
        assert_eq!(c.inlier, !flipped.contains(&c.frame.unwrap()), "frame {:?}", c.frame);
    }
}
