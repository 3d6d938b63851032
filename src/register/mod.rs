//! Registration of COLMAP sub-models into the world frame of reference ("baseline") poses.
//!
//! COLMAP's poses live in an arbitrary frame and scale and often come as several sub-models.
//! Each sub-model is registered on its *common frames*, the images that also have a reference
//! pose (matched by name or video frame index), with one of three methods:
//! - [`Method::Sim3`]: RANSAC over minimal sets of three camera centres with Umeyama, local
//!   refinement on the inliers, and a check that inlier rotations agree with the reference;
//! - [`Method::RigidRotavg`]: the method's published code — per common frame
//!   `T_i = P_colmap_i⁻¹ · P_ref_i`, rotation = Karcher mean, translation = element-wise median,
//!   no scale;
//! - [`Method::BestFrame`]: each `T_i` is a hypothesis; the one with the smallest total centre
//!   error over the common frames wins (what the method's text describes).
//!
//! A sub-model is left unregistered (and reported with the reason) when it has fewer than three
//! common frames, fewer than three inliers, or degenerate (collinear) common centres.
//!
//! With [`RegisterOptions::fill_gaps`], short gaps between posed frames of one sub-model (or of
//! the reference) are filled by interpolation ([`gaps`]); every frame left without a pose
//! records why ([`crate::poses::Unposed`]).

pub mod anchor;
mod estimate;
pub mod gaps;
pub mod pairs;

pub mod reference;

use std::path::{Path, PathBuf};

use serde::Serialize;

pub use crate::poses::FrameIndex;
pub use estimate::{COLLINEAR_RATIO, Correspondence};
pub use reference::{RefPose, Reference, ReferenceKind};

use crate::colmap::model::Reconstruction;
use crate::geometry::Sim3;
use crate::geometry::robust::ErrorStats;
use crate::poses::{FramePose, PoseTable};

/// The minimum number of inlier frames for a sub-model to count as registered.
pub const MIN_INLIERS: usize = 3;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Robust similarity (RANSAC + Umeyama + rotation check); estimates scale.
    Sim3,
    /// Karcher mean of per-frame rotations, median translation; no scale (published code).
    RigidRotavg,
    /// The single common frame whose transform fits the others best; no scale.
    BestFrame,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceFilter {
    /// Use only reference poses that passed the reference's own filter.
    Good,
    /// Use every reference pose (the method's "w/o filtering" variant).
    All,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Prefer {
    /// Keep the reference pose where both exist.
    Reference,
    /// Use the registered COLMAP pose where both exist.
    Colmap,
}

#[derive(Clone, Debug, Serialize)]
pub struct RegisterOptions {
    pub method: Method,
    /// Inlier threshold on camera-centre error, metres in the world frame.
    pub max_error: f64,
    /// Inlier threshold on rotation error, degrees (ignored without reference rotations).
    pub max_rotation_error_deg: f64,
    pub reference_filter: ReferenceFilter,
    pub prefer: Prefer,
    /// Length of the output pose table (at least the reference's and the largest posed frame + 1).
    pub num_frames: Option<usize>,
    /// RANSAC seed.
    pub seed: u64,
    /// Interpolate gaps of at most this many unposed frames ([`gaps`]); 0: none.
    pub fill_gaps: usize,
    /// How interpolated poses move between a gap's ends.
    pub gap_motion: gaps::GapMotion,
}

impl Default for RegisterOptions {
    fn default() -> Self {
        Self {
            method: Method::Sim3,
            max_error: 0.25,
            max_rotation_error_deg: 10.0,
            reference_filter: ReferenceFilter::Good,
            prefer: Prefer::Reference,
            num_frames: None,
            seed: 0,
            fill_gaps: 0,
            gap_motion: gaps::GapMotion::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("--max-error must be a positive number of metres, got {0}")]
    BadMaxError(f64),
    #[error("--max-rotation-error must be a positive number of degrees, got {0}")]
    BadMaxRotation(f64),
    #[error("method {0:?} needs reference rotations, but {1} has camera centres only (use --method sim3)")]
    NeedsRotations(Method, PathBuf),
    #[error("{0}: no reference poses{1}")]
    EmptyReference(PathBuf, &'static str),
    #[error("reading the depth maps for --depth: {0}")]
    Depth(#[from] crate::vq3d::depth::DepthError),
}

/// `world_from_model` as it appears in `registration.json`.
#[derive(Clone, Debug, Serialize)]
pub struct TransformJson {
    pub scale: f64,
    /// Unit quaternion `[w, x, y, z]` of the rotation.
    pub rotation_wxyz: [f64; 4],
    pub translation: [f64; 3],
    /// Row-major 4×4 `[s·R | t]`.
    pub matrix: [[f64; 4]; 4],
}

impl From<&Sim3> for TransformJson {
    fn from(s: &Sim3) -> Self {
        let m = s.to_matrix4();
        let q = s.rotation.quaternion();
        Self {
            scale: s.scale,
            rotation_wxyz: [q.w, q.i, q.j, q.k],
            translation: [s.translation.x, s.translation.y, s.translation.z],
            matrix: std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)])),
        }
    }
}

/// One common frame in the report.
#[derive(Clone, Debug, Serialize)]
pub struct CommonFrame {
    pub name: String,
    pub frame: Option<usize>,
    pub inlier: bool,
    pub position_error_m: Option<f64>,
    pub rotation_error_deg: Option<f64>,
}

/// The registration of one sub-model.
#[derive(Clone, Debug, Serialize)]
pub struct SubModelResult {
    /// The sub-model's folder name (`0`, `1`, …).
    pub name: String,
    /// Its index in the output sources (`submodel:k`).
    pub index: usize,
    pub num_images: usize,
    pub num_points3d: usize,
    pub num_common: usize,
    pub registered: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The estimated transform (also for an unregistered sub-model, when one was found).
    #[serde(skip_serializing)]
    pub world_from_model: Option<Sim3>,
    #[serde(rename = "world_from_model")]
    pub world_from_model_json: Option<TransformJson>,
    pub num_inliers: usize,
    /// Frames within the position threshold whose rotation disagreed.
    pub num_rotation_rejected: usize,
    /// Over the inliers.
    pub position_residual_m: ErrorStats,
    pub rotation_residual_deg: ErrorStats,
    /// Over every common frame.
    pub position_residual_all_m: ErrorStats,
    pub ransac_iterations: usize,
    /// Frames of the output that take their pose from this sub-model.
    pub frames_posed: usize,
    pub common_frames: Vec<CommonFrame>,
    /// Set when the sub-model was placed by one common frame and its depth map ([`anchor`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_anchor: Option<anchor::DepthAnchor>,
}

/// The whole registration: per sub-model results and the merged per-frame poses.
#[derive(Clone, Debug, Serialize)]
pub struct Registration {
    pub options: RegisterOptions,
    pub reference: PathBuf,
    pub reference_kind: ReferenceKind,
    pub reference_has_rotations: bool,
    pub num_reference_poses: usize,
    pub num_reference_used: usize,
    pub num_frames: usize,
    pub frames_from_reference: usize,
    pub frames_from_colmap: usize,
    pub frames_posed: usize,
    /// Frames posed by interpolation (included in `frames_posed`).
    pub frames_interpolated: usize,
    /// What gap filling did (absent without `fill_gaps`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gaps: Option<gaps::GapReport>,
    /// Model images whose name gives no video frame (kept in the registered models only).
    pub images_without_frame: usize,
    /// Frames that more than one registered sub-model poses (the first one wins).
    pub frames_in_several_submodels: usize,
    pub num_submodels: usize,
    pub num_registered: usize,
    pub submodels: Vec<SubModelResult>,
    #[serde(skip)]
    pub poses: PoseTable,
}

fn usable<'a>(
    reference: &'a Reference,
    name: &str,
    frame: Option<usize>,
    filter: ReferenceFilter,
) -> Option<&'a RefPose> {
    reference.lookup(name, frame).filter(|p| p.good || filter == ReferenceFilter::All)
}

/// The common frames of one sub-model.
pub fn correspondences(
    rec: &Reconstruction,
    reference: &Reference,
    frames: &FrameIndex,
    filter: ReferenceFilter,
) -> Vec<Correspondence> {
    rec.images
        .values()
        .filter_map(|im| {
            let frame = frames.frame_of(&im.name);
            usable(reference, &im.name, frame, filter).map(|r| Correspondence {
                image_id: im.id,
                name: im.name.clone(),
                frame,
                cam_from_model: im.cam_from_world,
                ref_center: r.center,
                ref_cam_from_world: r.cam_from_world,
            })
        })
        .collect()
}

/// Registers one sub-model from its common frames.
pub fn register_one(
    name: &str,
    index: usize,
    rec: &Reconstruction,
    corr: &[Correspondence],
    opts: &RegisterOptions,
) -> SubModelResult {
    let mut res = SubModelResult {
        name: name.to_string(),
        index,
        num_images: rec.images.len(),
        num_points3d: rec.points3d.len(),
        num_common: corr.len(),
        registered: false,
        reason: None,
        world_from_model: None,
        world_from_model_json: None,
        num_inliers: 0,
        num_rotation_rejected: 0,
        position_residual_m: ErrorStats::default(),
        rotation_residual_deg: ErrorStats::default(),
        position_residual_all_m: ErrorStats::default(),
        ransac_iterations: 0,
        frames_posed: 0,
        common_frames: corr
            .iter()
            .map(|c| CommonFrame {
                name: c.name.clone(),
                frame: c.frame,
                inlier: false,
                position_error_m: None,
                rotation_error_deg: None,
            })
            .collect(),
        depth_anchor: None,
    };
    if corr.len() < MIN_INLIERS {
        res.reason =
            Some(format!("only {} common frame(s) with the reference; at least {MIN_INLIERS} are needed", corr.len()));
        return res;
    }
    let est = estimate::estimate(corr, opts);
    res.ransac_iterations = est.iterations;
    let Some(s) = est.world_from_model else {
        res.reason = est.failure;
        return res;
    };
    score(&mut res, corr, s, opts);
    if let Some(f) = est.failure {
        res.reason = Some(f);
    } else if res.num_inliers < MIN_INLIERS {
        res.reason = Some(format!(
            "only {} inlier frame(s) of {} common (within {} m and {}°); at least {MIN_INLIERS} are needed",
            res.num_inliers,
            corr.len(),
            opts.max_error,
            opts.max_rotation_error_deg
        ));
    } else {
        res.registered = true;
    }
    res
}

/// Places a sub-model the similarity left unregistered (too few, collinear or disagreeing
/// common frames) on one common frame and its depth map ([`anchor`]), when most common
/// frames agree.
fn try_anchor(
    res: &mut SubModelResult,
    rec: &Reconstruction,
    corr: &[Correspondence],
    depth: &mut crate::vq3d::depth::DepthStore,
    opts: &RegisterOptions,
) -> Result<(), RegisterError> {
    if res.registered || corr.is_empty() {
        return Ok(());
    }
    if let Some((s, a)) = anchor::anchor(rec, corr, depth, opts)? {
        score(res, corr, s, opts);
        res.registered = true;
        res.reason = None;
        res.depth_anchor = Some(a);
    }
    Ok(())
}

/// Sets `res`'s transform and its residuals over the common frames.
fn score(res: &mut SubModelResult, corr: &[Correspondence], s: Sim3, opts: &RegisterOptions) {
    res.world_from_model = Some(s);
    res.world_from_model_json = Some(TransformJson::from(&s));
    res.num_rotation_rejected = 0;
    let mut pos_in = Vec::new();
    let mut rot_in = Vec::new();
    let mut pos_all = Vec::new();
    for (c, cf) in corr.iter().zip(res.common_frames.iter_mut()) {
        let pe = estimate::position_error(&s, c);
        let re = estimate::rotation_error_deg(&s, c);
        cf.position_error_m = Some(pe);
        cf.rotation_error_deg = re;
        cf.inlier = estimate::is_inlier(&s, c, opts);
        pos_all.push(pe);
        if cf.inlier {
            pos_in.push(pe);
            if let Some(r) = re {
                rot_in.push(r);
            }
        } else if pe <= opts.max_error {
            res.num_rotation_rejected += 1;
        }
    }
    res.num_inliers = pos_in.len();
    res.position_residual_m = ErrorStats::of(&pos_in);
    res.rotation_residual_deg = ErrorStats::of(&rot_in);
    res.position_residual_all_m = ErrorStats::of(&pos_all);
}

/// Registers every sub-model and merges the registered poses with the reference poses into one
/// per-frame table.
pub fn register(
    models: &[(String, Reconstruction)],
    reference: &Reference,
    frames: &FrameIndex,
    opts: &RegisterOptions,
) -> Result<Registration, RegisterError> {
    register_with_pairs(models, reference, frames, opts, None, None)
}

/// [`register`]; with gap filling on, the frames of longer gaps posed from the verified image
/// pairs of the reconstruction's database ([`pairs`]); with depth maps, sub-models with one or
/// two (or collinear) common frames anchored on a frame and its depth ([`anchor`]).
pub fn register_with_pairs(
    models: &[(String, Reconstruction)],
    reference: &Reference,
    frames: &FrameIndex,
    opts: &RegisterOptions,
    pairs: Option<&pairs::PairMatches>,
    mut depth: Option<&mut crate::vq3d::depth::DepthStore>,
) -> Result<Registration, RegisterError> {
    if !(opts.max_error > 0.0 && opts.max_error.is_finite()) {
        return Err(RegisterError::BadMaxError(opts.max_error));
    }
    if opts.max_rotation_error_deg.is_nan() || opts.max_rotation_error_deg <= 0.0 {
        return Err(RegisterError::BadMaxRotation(opts.max_rotation_error_deg));
    }
    if reference.is_empty() {
        return Err(RegisterError::EmptyReference(reference.path.clone(), ""));
    }
    let has_rot = reference.has_rotations();
    if opts.method != Method::Sim3 && !has_rot {
        return Err(RegisterError::NeedsRotations(opts.method, reference.path.clone()));
    }
    let used = |p: &RefPose| p.good || opts.reference_filter == ReferenceFilter::All;
    let num_reference_used = if reference.by_name.is_empty() {
        reference.by_frame.values().filter(|p| used(p)).count()
    } else {
        reference.by_name.values().filter(|p| used(p)).count()
    };
    if num_reference_used == 0 {
        return Err(RegisterError::EmptyReference(
            reference.path.clone(),
            " pass the reference's filter (try --reference-filter all)",
        ));
    }

    let mut submodels = Vec::with_capacity(models.len());
    for (k, (name, rec)) in models.iter().enumerate() {
        let corr = correspondences(rec, reference, frames, opts.reference_filter);
        let mut res = register_one(name, k, rec, &corr, opts);
        if let Some(d) = depth.as_deref_mut() {
            try_anchor(&mut res, rec, &corr, d, opts)?;
        }
        submodels.push(res);
    }

    // Merge into one table.
    let mut max_frame = 0usize;
    let mut images_without_frame = 0;
    for (_, rec) in models {
        for im in rec.images.values() {
            match frames.frame_of(&im.name) {
                Some(f) => max_frame = max_frame.max(f + 1),
                None => images_without_frame += 1,
            }
        }
    }
    let max_ref = reference.by_frame.keys().next_back().map_or(0, |f| f + 1);
    let n = opts.num_frames.unwrap_or(0).max(reference.num_frames).max(max_ref).max(max_frame);
    let mut poses = PoseTable::with_len(n);
    let mut from_ref = vec![false; n];
    for (&f, p) in &reference.by_frame {
        if let Some(cfw) = p.cam_from_world {
            poses.set(f, FramePose { cam_from_world: cfw, good: used(p), source: "reference".into() });
            from_ref[f] = used(p);
        }
    }
    let mut from_colmap = vec![false; n];
    let mut several = 0;
    // The run each posed frame belongs to (for gap filling), and the images of unregistered
    // sub-models (for the reason a frame has no pose).
    let mut runs: Vec<Option<gaps::RunPose>> = vec![None; n];
    for (&f, p) in &reference.by_frame {
        if let (true, Some(cfw)) = (from_ref[f], p.cam_from_world) {
            runs[f] = Some(gaps::RunPose { segment: gaps::Segment::Reference, cam_from_world: cfw });
        }
    }
    let mut in_unregistered = vec![false; n];
    // The sub-model image of each frame a run of a sub-model holds: (model, image id).
    let mut image_at: std::collections::HashMap<usize, (usize, u32)> = Default::default();
    for (res, (_, rec)) in submodels.iter_mut().zip(models) {
        let (true, Some(s)) = (res.registered, res.world_from_model) else {
            rec.images.values().filter_map(|im| frames.frame_of(&im.name)).for_each(|f| in_unregistered[f] = true);
            continue;
        };
        let source = format!("submodel:{}", res.index);
        for im in rec.images.values() {
            let Some(f) = frames.frame_of(&im.name) else { continue };
            if from_colmap[f] {
                several += 1;
                continue;
            }
            let in_world = s.transform_cam_from(&im.cam_from_world);
            runs[f] = Some(gaps::RunPose { segment: gaps::Segment::Submodel(res.index), cam_from_world: in_world });
            image_at.insert(f, (res.index, im.id));
            if from_ref[f] && opts.prefer == Prefer::Reference {
                continue;
            }
            poses.set(f, FramePose { cam_from_world: in_world, good: true, source: source.clone() });
            from_colmap[f] = true;
            from_ref[f] = false;
            res.frames_posed += 1;
        }
    }
    let mut gap_report =
        (opts.fill_gaps > 0).then(|| gaps::fill_gaps(&mut poses, &runs, opts.fill_gaps, opts.gap_motion));
    if let (Some(report), Some(pairs)) = (gap_report.as_mut(), pairs) {
        let point_of = |g: usize, k: u32| {
            let &(m, id) = image_at.get(&g)?;
            let rec = &models[m].1;
            let p3 = rec.images.get(&id)?.points2d.get(k as usize)?.point3d()?;
            let sim = submodels[m].world_from_model?;
            Some(sim.transform_point(&rec.points3d.get(&p3)?.xyz))
        };
        report.from_pairs = pairs::pose_from_pairs(&mut poses, &runs, pairs, point_of);
    }
    gaps::mark_unposed(&mut poses, &in_unregistered, gap_report.is_some());
    let frames_from_reference = from_ref.iter().filter(|x| **x).count();
    let frames_from_colmap = from_colmap.iter().filter(|x| **x).count();
    let num_registered = submodels.iter().filter(|s| s.registered).count();
    Ok(Registration {
        options: opts.clone(),
        reference: reference.path.clone(),
        reference_kind: reference.kind,
        reference_has_rotations: has_rot,
        num_reference_poses: reference.len(),
        num_reference_used,
        num_frames: n,
        frames_from_reference,
        frames_from_colmap,
        frames_posed: poses.num_posed(true),
        frames_interpolated: poses.num_interpolated(),
        gaps: gap_report,
        images_without_frame,
        frames_in_several_submodels: several,
        num_submodels: models.len(),
        num_registered,
        submodels,
        poses,
    })
}

/// A copy of `rec` moved into the world frame by `world_from_model` (poses and points, and the
/// frames and rigs of a COLMAP ≥ 3.12 model).
pub fn transform_reconstruction(rec: &Reconstruction, world_from_model: &Sim3) -> Reconstruction {
    rec.transformed(world_from_model)
}

/// File names inside the output folder.
pub const OUT_POSES_JSON: &str = "poses.json";
pub const OUT_EGOLOC_JSON: &str = "egoloc_poses.json";
pub const OUT_REPORT: &str = "registration.json";
pub const OUT_MODELS: &str = "models";

/// Writes every output into `out`: `poses.json`, the npy pair, `egoloc_poses.json`,
/// `registration.json`, and `models/<name>/` for each registered sub-model. Each file is
/// written atomically; each model folder is built beside its place and renamed into it.
pub fn write_outputs(
    reg: &Registration,
    models: &[(String, Reconstruction)],
    out: &Path,
    clip_uid: &str,
) -> anyhow::Result<()> {
    write_outputs_as(reg, models, out, clip_uid, None)
}

/// [`write_outputs`], with the models written in `layout` (COLMAP 3.8's or ≥ 3.12's files;
/// `None`: each in the layout it was read in).
pub fn write_outputs_as(
    reg: &Registration,
    models: &[(String, Reconstruction)],
    out: &Path,
    clip_uid: &str,
    layout: Option<crate::colmap::model::ModelLayout>,
) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let models_dir = out.join(OUT_MODELS);
    for (res, (_, rec)) in reg.submodels.iter().zip(models) {
        let (true, Some(s)) = (res.registered, res.world_from_model) else { continue };
        let dst = models_dir.join(&res.name);
        let staging = crate::io_util::staging_dir(&dst).with_context(|| format!("staging {}", dst.display()))?;
        let mut moved = transform_reconstruction(rec, &s);
        if let Some(l) = layout {
            moved = moved.to_layout(l);
        }
        let written = crate::colmap::model::write_model_bin(&moved, &staging)
            .with_context(|| format!("writing the registered model {}", dst.display()));
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
        crate::io_util::commit_dir(&staging, &dst)
            .with_context(|| format!("moving the model into {}", dst.display()))?;
    }
    reg.poses.write_npy(out)?;
    reg.poses.write_egoloc_json(&out.join(OUT_EGOLOC_JSON), clip_uid)?;
    reg.poses.write_json(&out.join(OUT_POSES_JSON))?;
    crate::io_util::write_json_atomic(&out.join(OUT_REPORT), reg)
        .with_context(|| format!("writing {}", out.join(OUT_REPORT).display()))?;
    Ok(())
}

/// Reads the COLMAP side: a `sparse/` folder of sub-models or one model folder.
pub fn read_models(path: &Path) -> anyhow::Result<Vec<(String, Reconstruction)>> {
    use anyhow::Context;
    let models = crate::colmap::model::read_sparse(path)
        .with_context(|| format!("reading the COLMAP model(s) in {}", path.display()))?;
    if models.is_empty() {
        anyhow::bail!(
            "{}: no COLMAP sub-models found (expected 0/, 1/, … or cameras/images/points3D files)",
            path.display()
        );
    }
    Ok(models)
}

/// A human-readable summary of a registration.
pub fn summary_table(reg: &Registration) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "method {:?}, reference {} ({:?}, {} poses, {} used), {} of {} sub-models registered",
        reg.options.method,
        reg.reference.display(),
        reg.reference_kind,
        reg.num_reference_poses,
        reg.num_reference_used,
        reg.num_registered,
        reg.num_submodels
    );
    let _ = writeln!(
        s,
        "{:>8} {:>7} {:>7} {:>8} {:>10} {:>12} {:>10}  status",
        "model", "images", "common", "inliers", "scale", "pos RMSE m", "rot med °"
    );
    for m in &reg.submodels {
        let f = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        let _ = writeln!(
            s,
            "{:>8} {:>7} {:>7} {:>8} {:>10} {:>12} {:>10}  {}",
            m.name,
            m.num_images,
            m.num_common,
            m.num_inliers,
            f(m.world_from_model.map(|w| w.scale), 4),
            f(m.position_residual_m.rmse, 4),
            f(m.rotation_residual_deg.median, 2),
            if let (true, Some(a)) = (m.registered, &m.depth_anchor) {
                format!("registered: anchored on {} and its depth ({} points)", a.image, a.points)
            } else if m.registered {
                "registered".to_string()
            } else {
                format!("unregistered: {}", m.reason.as_deref().unwrap_or(""))
            }
        );
    }
    let _ = writeln!(
        s,
        "{} of {} frames posed ({} from the reference, {} from COLMAP, {} interpolated)",
        reg.frames_posed, reg.num_frames, reg.frames_from_reference, reg.frames_from_colmap, reg.frames_interpolated
    );
    if let Some(g) = &reg.gaps {
        let _ = writeln!(
            s,
            "gaps of at most {} frames: {} filled ({} frames); left: {} longer, {} across a sub-model boundary, {} at a \
             scale break, {} in fast turns",
            g.max_gap,
            g.gaps_filled,
            g.frames_filled,
            g.gaps_too_long,
            g.gaps_across_boundary,
            g.gaps_at_scale_break,
            g.gaps_in_fast_turns
        );
        if g.from_pairs > 0 {
            let _ = writeln!(s, "{} frames of longer gaps posed from verified image pairs", g.from_pairs);
        }
    }
    s
}
