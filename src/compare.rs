//! Two sets of camera poses against each other: COLMAP models (or `sparse/` folders), our poses
//! JSON, the Ego4D npy pair, or TUM trajectories. Frames are matched by image name or video
//! frame index; each pair of sub-models (`A`'s group × `B`'s group) gets its own alignment
//! `a_from_b` (similarity, rigid, or none; robust when `max_error` is given), and the report
//! gives absolute trajectory error of the camera centres, rotation error, relative pose error
//! over a frame delta, per sub-model and overall, plus points and reprojection error where both
//! sides are COLMAP models.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use crate::colmap::model::Reconstruction;
use crate::geometry::ransac::{RansacOptions, ransac_sim3};
use crate::geometry::robust::ErrorStats;
use crate::geometry::{Rigid3, Sim3, umeyama};
use crate::poses::{NPY_POSES, PoseTable, frame_index_from_name};
use crate::register::TransformJson;

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error(transparent)]
    Poses(#[from] crate::poses::PoseError),
    #[error("{path}: reading the COLMAP model(s): {msg}")]
    Model { path: PathBuf, msg: String },
    #[error("{0}")]
    Options(String),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Align {
    /// Similarity (scale, rotation, translation).
    Sim3,
    /// Rigid (rotation, translation).
    Se3,
    /// Compare as given.
    None,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SideKind {
    Colmap,
    PosesJson,
    Npy,
    Tum,
}

/// One posed image / frame of a side.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: Option<String>,
    pub frame: Option<usize>,
    pub cam_from_world: Rigid3,
    /// Index into the side's `groups` (sub-models).
    pub group: usize,
}

/// One side of the comparison.
#[derive(Clone, Debug)]
pub struct Side {
    pub path: PathBuf,
    pub kind: SideKind,
    pub groups: Vec<String>,
    pub entries: Vec<Entry>,
    /// The models, when the side is COLMAP.
    pub models: Option<Vec<(String, Reconstruction)>>,
}

#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Frames per second for TUM timestamps (frame = round(t·fps)); without it, integral
    /// timestamps are frame indices and others are matched by their text.
    pub tum_fps: Option<f64>,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CompareError + '_ {
    move |source| CompareError::Io { path: path.to_path_buf(), source }
}

impl Side {
    /// From a per-frame pose table (only frames that passed its filter count as posed).
    pub fn from_table(table: &PoseTable, kind: SideKind, path: &Path) -> Self {
        let entries = table
            .frames
            .iter()
            .enumerate()
            .filter_map(|(i, f)| {
                f.as_ref().filter(|p| p.good).map(|p| Entry {
                    name: None,
                    frame: Some(i),
                    cam_from_world: p.cam_from_world,
                    group: 0,
                })
            })
            .collect();
        Self { path: path.to_path_buf(), kind, groups: vec!["0".into()], entries, models: None }
    }

    /// From COLMAP sub-models (frames from the image names).
    pub fn from_models(models: Vec<(String, Reconstruction)>, path: &Path) -> Self {
        let mut entries = Vec::new();
        for (g, (_, rec)) in models.iter().enumerate() {
            for im in rec.images.values() {
                entries.push(Entry {
                    name: Some(im.name.clone()),
                    frame: frame_index_from_name(&im.name),
                    cam_from_world: im.cam_from_world,
                    group: g,
                });
            }
        }
        Self {
            path: path.to_path_buf(),
            kind: SideKind::Colmap,
            groups: models.iter().map(|(n, _)| n.clone()).collect(),
            entries,
            models: Some(models),
        }
    }

    /// Reads a side, recognised by its path (see the module docs).
    pub fn read(path: &Path, opts: &LoadOptions) -> Result<Self, CompareError> {
        if path.is_dir() {
            if path.join(NPY_POSES).exists() {
                return Ok(Self::from_table(&PoseTable::read_npy(path)?, SideKind::Npy, path));
            }
            let models = crate::colmap::model::read_sparse(path)
                .map_err(|e| CompareError::Model { path: path.to_path_buf(), msg: e.to_string() })?;
            if models.is_empty() {
                return Err(CompareError::Format {
                    path: path.to_path_buf(),
                    msg: format!("neither a COLMAP model / sparse folder nor a folder with {NPY_POSES}"),
                });
            }
            return Ok(Self::from_models(models, path));
        }
        if !path.exists() {
            return Err(CompareError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            });
        }
        match path.extension().and_then(|e| e.to_str()) {
            Some("npy") => Ok(Self::from_table(&PoseTable::read_npy(path)?, SideKind::Npy, path)),
            Some("json") => Ok(Self::from_table(&PoseTable::read_any(path, None)?, SideKind::PosesJson, path)),
            _ => Self::read_tum(path, opts),
        }
    }

    /// TUM trajectory: `timestamp tx ty tz qx qy qz qw` per line (world_from_cam: the camera
    /// position and orientation), `#` comments.
    pub fn read_tum(path: &Path, opts: &LoadOptions) -> Result<Self, CompareError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let mut entries = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let bad = |why: &str| CompareError::Format {
                path: path.to_path_buf(),
                msg: format!("line {}: {why}; expected a TUM line `timestamp tx ty tz qx qy qz qw`", i + 1),
            };
            let parts: Vec<&str> = line.split_whitespace().collect();
            if parts.len() != 8 {
                return Err(bad(&format!("{} fields", parts.len())));
            }
            let v: Vec<f64> =
                parts.iter().map(|p| p.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad("not a number"))?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(bad("not finite"));
            }
            let q = nalgebra::Quaternion::new(v[7], v[4], v[5], v[6]);
            if q.norm().is_nan() || q.norm() <= 1e-6 {
                return Err(bad("zero quaternion"));
            }
            let world_from_cam = Rigid3::new(UnitQuaternion::from_quaternion(q), Vector3::new(v[1], v[2], v[3]));
            let ts = v[0];
            let frame = match opts.tum_fps {
                Some(fps) => Some((ts * fps).round().max(0.0) as usize),
                None if ts >= 0.0 && ts.fract() == 0.0 => Some(ts as usize),
                None => None,
            };
            entries.push(Entry {
                name: Some(parts[0].to_string()),
                frame,
                cam_from_world: world_from_cam.inverse(),
                group: 0,
            });
        }
        if entries.is_empty() {
            return Err(CompareError::Format {
                path: path.to_path_buf(),
                msg: "no poses (TUM lines) in the file".into(),
            });
        }
        Ok(Self { path: path.to_path_buf(), kind: SideKind::Tum, groups: vec!["0".into()], entries, models: None })
    }
}

#[derive(Clone, Debug)]
pub struct CompareOptions {
    pub align: Align,
    /// Robust alignment: RANSAC inlier threshold on centre distance (units of A).
    pub max_error: Option<f64>,
    /// Frame delta for the relative pose error.
    pub delta: usize,
    pub seed: u64,
}

impl Default for CompareOptions {
    fn default() -> Self {
        Self { align: Align::Sim3, max_error: None, delta: 1, seed: 0 }
    }
}

/// The alignment of one group pair.
#[derive(Clone, Debug, Serialize)]
pub struct AlignmentJson {
    /// Maps B's frame into A's.
    pub a_from_b: TransformJson,
    pub pairs: usize,
    pub inliers: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct RpeStats {
    pub delta: usize,
    pub pairs: usize,
    pub translation: ErrorStats,
    pub rotation_deg: ErrorStats,
}

/// One A sub-model × B sub-model with common frames.
#[derive(Clone, Debug, Serialize)]
pub struct GroupReport {
    pub a_submodel: String,
    pub b_submodel: String,
    pub pairs: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alignment: Option<AlignmentJson>,
    #[serde(skip)]
    pub a_from_b: Option<Sim3>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub ate: ErrorStats,
    pub rotation_error_deg: ErrorStats,
    pub rpe: RpeStats,
}

#[derive(Clone, Debug, Serialize)]
pub struct SideSummary {
    pub path: PathBuf,
    pub kind: SideKind,
    pub posed: usize,
    pub submodels: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points3d: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_reprojection_error_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub observations: Option<usize>,
}

/// Every matched frame with its errors (for `--per-frame` and the plot).
#[derive(Clone, Debug, Serialize)]
pub struct FrameRow {
    pub name: String,
    pub frame: Option<usize>,
    pub a_submodel: String,
    pub b_submodel: String,
    pub aligned: bool,
    pub inlier: bool,
    pub position_error: Option<f64>,
    pub rotation_error_deg: Option<f64>,
    pub a_center: [f64; 3],
    /// B's centre after alignment (in A's frame).
    pub b_center: Option<[f64; 3]>,
}

#[derive(Clone, Debug, Serialize)]
pub struct CompareReport {
    pub a: SideSummary,
    pub b: SideSummary,
    /// `name` or `frame`.
    pub matched_by: String,
    pub posed_in_both: usize,
    pub only_in_a: usize,
    pub only_in_b: usize,
    pub align: Align,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_error: Option<f64>,
    /// The alignment when there is a single group pair.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alignment: Option<AlignmentJson>,
    /// Over every aligned pair (units of A).
    pub ate: ErrorStats,
    /// Over the alignment inliers only (equals `ate` without `max_error`).
    pub ate_inliers: ErrorStats,
    pub rotation_error_deg: ErrorStats,
    pub rpe: RpeStats,
    /// Pairs in groups too small to align (fewer than 3 common frames).
    pub unaligned_pairs: usize,
    pub groups: Vec<GroupReport>,
    #[serde(skip)]
    pub rows: Vec<FrameRow>,
    /// Every posed centre of A, per A group, for the plot.
    #[serde(skip)]
    pub a_tracks: Vec<(String, Vec<[f64; 3]>)>,
}

fn summary(side: &Side) -> SideSummary {
    let (mut points, mut reproj, mut obs) = (None, None, None);
    if let Some(models) = &side.models {
        let n: usize = models.iter().map(|(_, r)| r.points3d.len()).sum();
        let (mut sum, mut count) = (0.0, 0usize);
        for (_, r) in models {
            for p in r.points3d.values() {
                if p.error.is_finite() {
                    sum += p.error * p.track.len() as f64;
                    count += p.track.len();
                }
            }
        }
        points = Some(n);
        obs = Some(count);
        reproj = (count > 0).then(|| sum / count as f64);
    }
    SideSummary {
        path: side.path.clone(),
        kind: side.kind,
        posed: side.entries.len(),
        submodels: side.groups.clone(),
        points3d: points,
        mean_reprojection_error_px: reproj,
        observations: obs,
    }
}

fn basename(s: &str) -> &str {
    s.rsplit(['/', '\\']).next().unwrap_or(s)
}

/// Matched pairs `(index in A, index in B)` and how they were matched.
pub fn match_entries(a: &Side, b: &Side) -> (Vec<(usize, usize)>, &'static str) {
    let names = |s: &Side| -> HashMap<String, usize> {
        s.entries
            .iter()
            .enumerate()
            .filter_map(|(i, e)| e.name.as_ref().map(|n| (basename(n).to_string(), i)))
            .collect()
    };
    let (na, nb) = (names(a), names(b));
    let by_name: Vec<(usize, usize)> = na.iter().filter_map(|(n, &i)| nb.get(n).map(|&j| (i, j))).collect::<Vec<_>>();
    let frames = |s: &Side| -> HashMap<usize, usize> {
        s.entries.iter().enumerate().filter_map(|(i, e)| e.frame.map(|f| (f, i))).collect()
    };
    let (fa, fb) = (frames(a), frames(b));
    let by_frame: Vec<(usize, usize)> = fa.iter().filter_map(|(f, &i)| fb.get(f).map(|&j| (i, j))).collect();
    let (mut pairs, how) =
        if by_name.len() >= by_frame.len() && !by_name.is_empty() { (by_name, "name") } else { (by_frame, "frame") };
    pairs.sort();
    (pairs, how)
}

fn align_pairs(a: &[Vector3<f64>], b: &[Vector3<f64>], opts: &CompareOptions) -> Result<(Sim3, Vec<bool>), String> {
    if opts.align == Align::None {
        return Ok((Sim3::identity(), vec![true; a.len()]));
    }
    let with_scale = opts.align == Align::Sim3;
    if a.len() < 3 {
        return Err(format!("only {} common frame(s); at least 3 are needed to align", a.len()));
    }
    match opts.max_error {
        None => umeyama(b, a, with_scale)
            .map(|s| (s, vec![true; a.len()]))
            .ok_or_else(|| "degenerate geometry: the common camera centres are collinear".to_string()),
        Some(t) => {
            let ro = RansacOptions { max_error: t, with_scale, seed: opts.seed, ..Default::default() };
            let r = ransac_sim3(b, a, &ro)
                .ok_or_else(|| "degenerate geometry: no non-collinear triple of common frames".to_string())?;
            if r.num_inliers < 3 {
                return Err(format!("only {} inlier(s) within {t}", r.num_inliers));
            }
            let idx: Vec<usize> = (0..a.len()).filter(|&i| r.inliers[i]).collect();
            let pa: Vec<_> = idx.iter().map(|&i| a[i]).collect();
            let pb: Vec<_> = idx.iter().map(|&i| b[i]).collect();
            let s = umeyama(&pb, &pa, with_scale).unwrap_or(r.model);
            let inl = a.iter().zip(b).map(|(x, y)| (s.transform_point(y) - x).norm() <= t).collect();
            Ok((s, inl))
        }
    }
}

fn rpe(pairs: &[(usize, usize)], a: &Side, b: &Side, s: &Sim3, delta: usize) -> (Vec<f64>, Vec<f64>) {
    // Order by frame index when every pair has one, else by position in the list.
    let with_frames = pairs.iter().all(|&(i, _)| a.entries[i].frame.is_some());
    let mut trans = Vec::new();
    let mut rots = Vec::new();
    let moved = |j: usize| s.transform_cam_from(&b.entries[j].cam_from_world);
    let mut push = |p: (usize, usize), q: (usize, usize)| {
        let a_rel = a.entries[q.0].cam_from_world.compose(&a.entries[p.0].cam_from_world.inverse());
        let b_rel = moved(q.1).compose(&moved(p.1).inverse());
        trans.push((a_rel.translation - b_rel.translation).norm());
        rots.push(a_rel.rotation.angle_to(&b_rel.rotation).to_degrees());
    };
    if with_frames {
        let by_frame: HashMap<usize, (usize, usize)> =
            pairs.iter().map(|&(i, j)| (a.entries[i].frame.unwrap(), (i, j))).collect();
        let mut frames: Vec<usize> = by_frame.keys().copied().collect();
        frames.sort();
        for f in frames {
            if let Some(&q) = by_frame.get(&(f + delta)) {
                push(by_frame[&f], q);
            }
        }
    } else {
        for k in 0..pairs.len().saturating_sub(delta) {
            push(pairs[k], pairs[k + delta]);
        }
    }
    (trans, rots)
}

/// Compares `b` against `a`.
pub fn compare(a: &Side, b: &Side, opts: &CompareOptions) -> Result<CompareReport, CompareError> {
    if let Some(t) = opts.max_error
        && !(t > 0.0 && t.is_finite())
    {
        return Err(CompareError::Options(format!("--max-error must be a positive distance, got {t}")));
    }
    if opts.delta == 0 {
        return Err(CompareError::Options("--delta must be at least 1".into()));
    }
    let (pairs, how) = match_entries(a, b);
    // Pairs per (A group, B group): each gets its own alignment.
    let mut groups: std::collections::BTreeMap<(usize, usize), Vec<(usize, usize)>> = Default::default();
    for &(i, j) in &pairs {
        groups.entry((a.entries[i].group, b.entries[j].group)).or_default().push((i, j));
    }
    let mut reports = Vec::new();
    let mut rows = Vec::new();
    let (mut all_pos, mut all_pos_in, mut all_rot, mut all_rpe_t, mut all_rpe_r) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut unaligned = 0;
    for ((ga, gb), gp) in &groups {
        let ca: Vec<_> = gp.iter().map(|&(i, _)| a.entries[i].cam_from_world.center()).collect();
        let cb: Vec<_> = gp.iter().map(|&(_, j)| b.entries[j].cam_from_world.center()).collect();
        let aligned = align_pairs(&ca, &cb, opts);
        let (a_name, b_name) = (a.groups[*ga].clone(), b.groups[*gb].clone());
        let mut g = GroupReport {
            a_submodel: a_name.clone(),
            b_submodel: b_name.clone(),
            pairs: gp.len(),
            alignment: None,
            a_from_b: None,
            reason: None,
            ate: ErrorStats::default(),
            rotation_error_deg: ErrorStats::default(),
            rpe: RpeStats {
                delta: opts.delta,
                pairs: 0,
                translation: ErrorStats::default(),
                rotation_deg: ErrorStats::default(),
            },
        };
        let row = |k: usize, s: Option<(&Sim3, bool)>| {
            let (i, j) = gp[k];
            let ea = &a.entries[i];
            let eb = &b.entries[j];
            let c = ca[k];
            let (pos, rot, bc, inl) = match s {
                Some((s, inl)) => {
                    let moved = s.transform_cam_from(&eb.cam_from_world);
                    let bc = moved.center();
                    (
                        Some((bc - c).norm()),
                        Some(ea.cam_from_world.rotation.angle_to(&moved.rotation).to_degrees()),
                        Some([bc.x, bc.y, bc.z]),
                        inl,
                    )
                }
                None => (None, None, None, false),
            };
            FrameRow {
                name: ea
                    .name
                    .clone()
                    .or_else(|| eb.name.clone())
                    .unwrap_or_else(|| ea.frame.map_or(String::new(), |f| f.to_string())),
                frame: ea.frame.or(eb.frame),
                a_submodel: a_name.clone(),
                b_submodel: b_name.clone(),
                aligned: s.is_some(),
                inlier: inl,
                position_error: pos,
                rotation_error_deg: rot,
                a_center: [c.x, c.y, c.z],
                b_center: bc,
            }
        };
        match aligned {
            Err(reason) => {
                g.reason = Some(reason);
                unaligned += gp.len();
                for k in 0..gp.len() {
                    rows.push(row(k, None));
                }
            }
            Ok((s, inl)) => {
                let mut pos = Vec::new();
                let mut rot = Vec::new();
                for (k, &is_in) in inl.iter().enumerate() {
                    let r = row(k, Some((&s, is_in)));
                    pos.push(r.position_error.unwrap());
                    rot.push(r.rotation_error_deg.unwrap());
                    if is_in {
                        all_pos_in.push(r.position_error.unwrap());
                    }
                    rows.push(r);
                }
                let (rt, rr) = rpe(gp, a, b, &s, opts.delta);
                g.rpe = RpeStats {
                    delta: opts.delta,
                    pairs: rt.len(),
                    translation: ErrorStats::of(&rt),
                    rotation_deg: ErrorStats::of(&rr),
                };
                g.ate = ErrorStats::of(&pos);
                g.rotation_error_deg = ErrorStats::of(&rot);
                g.alignment = Some(AlignmentJson {
                    a_from_b: TransformJson::from(&s),
                    pairs: gp.len(),
                    inliers: inl.iter().filter(|x| **x).count(),
                });
                g.a_from_b = Some(s);
                all_pos.extend(pos);
                all_rot.extend(rot);
                all_rpe_t.extend(rt);
                all_rpe_r.extend(rr);
            }
        }
        reports.push(g);
    }
    let in_a: std::collections::HashSet<usize> = pairs.iter().map(|p| p.0).collect();
    let mut a_tracks: Vec<(String, Vec<[f64; 3]>)> = a.groups.iter().map(|g| (g.clone(), Vec::new())).collect();
    let mut order: Vec<usize> = (0..a.entries.len()).collect();
    order.sort_by_key(|&i| (a.entries[i].frame, a.entries[i].name.clone()));
    for i in order {
        let c = a.entries[i].cam_from_world.center();
        a_tracks[a.entries[i].group].1.push([c.x, c.y, c.z]);
    }
    let single = (reports.len() == 1).then(|| reports[0].alignment.clone()).flatten();
    Ok(CompareReport {
        a: summary(a),
        b: summary(b),
        matched_by: how.into(),
        posed_in_both: pairs.len(),
        only_in_a: a.entries.len() - in_a.len(),
        only_in_b: b.entries.len() - pairs.len(),
        align: opts.align,
        max_error: opts.max_error,
        alignment: single,
        ate: ErrorStats::of(&all_pos),
        ate_inliers: ErrorStats::of(&all_pos_in),
        rotation_error_deg: ErrorStats::of(&all_rot),
        rpe: RpeStats {
            delta: opts.delta,
            pairs: all_rpe_t.len(),
            translation: ErrorStats::of(&all_rpe_t),
            rotation_deg: ErrorStats::of(&all_rpe_r),
        },
        unaligned_pairs: unaligned,
        groups: reports,
        rows,
        a_tracks,
    })
}

/// Writes every matched frame's errors as CSV.
pub fn write_per_frame_csv(report: &CompareReport, path: &Path) -> std::io::Result<()> {
    crate::io_util::write_atomic(path, |w| {
        let mut c = csv::Writer::from_writer(w);
        c.write_record([
            "name",
            "frame",
            "a_submodel",
            "b_submodel",
            "aligned",
            "inlier",
            "position_error",
            "rotation_error_deg",
            "a_x",
            "a_y",
            "a_z",
            "b_x",
            "b_y",
            "b_z",
        ])?;
        let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        for r in &report.rows {
            let b = r.b_center;
            c.write_record([
                r.name.clone(),
                r.frame.map_or(String::new(), |f| f.to_string()),
                r.a_submodel.clone(),
                r.b_submodel.clone(),
                r.aligned.to_string(),
                r.inlier.to_string(),
                opt(r.position_error),
                opt(r.rotation_error_deg),
                format!("{}", r.a_center[0]),
                format!("{}", r.a_center[1]),
                format!("{}", r.a_center[2]),
                opt(b.map(|b| b[0])),
                opt(b.map(|b| b[1])),
                opt(b.map(|b| b[2])),
            ])?;
        }
        c.flush()?;
        Ok(())
    })
}

/// A human-readable report.
pub fn summary_text(r: &CompareReport) -> String {
    use std::fmt::Write;
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.6}"));
    let mut s = String::new();
    let side = |s: &mut String, label: &str, x: &SideSummary| {
        let _ = write!(
            s,
            "{label}: {} ({:?}), {} posed in {} sub-model(s)",
            x.path.display(),
            x.kind,
            x.posed,
            x.submodels.len()
        );
        if let (Some(p), Some(e)) = (x.points3d, x.mean_reprojection_error_px) {
            let _ = write!(s, ", {p} points, mean reprojection error {e:.4} px");
        }
        let _ = writeln!(s);
    };
    side(&mut s, "A", &r.a);
    side(&mut s, "B", &r.b);
    let _ = writeln!(
        s,
        "matched by {}: {} in both, {} only in A, {} only in B",
        r.matched_by, r.posed_in_both, r.only_in_a, r.only_in_b
    );
    for g in &r.groups {
        let _ = write!(s, "A:{} × B:{}: {} pairs", g.a_submodel, g.b_submodel, g.pairs);
        match (&g.alignment, &g.reason) {
            (Some(al), _) => {
                let t = &al.a_from_b;
                let _ = writeln!(
                    s,
                    ", a_from_b scale {:.6}, rotation {:.4}°, translation [{:.4}, {:.4}, {:.4}], {} inliers; ATE RMSE {} max {}, rotation mean {}°, RPE(Δ{}) {}",
                    t.scale,
                    g.a_from_b.map_or(0.0, |x| x.rotation.angle().to_degrees()),
                    t.translation[0],
                    t.translation[1],
                    t.translation[2],
                    al.inliers,
                    f(g.ate.rmse),
                    f(g.ate.max),
                    f(g.rotation_error_deg.mean),
                    g.rpe.delta,
                    f(g.rpe.translation.rmse)
                );
            }
            (None, Some(why)) => {
                let _ = writeln!(s, ": not aligned ({why})");
            }
            _ => {
                let _ = writeln!(s);
            }
        }
    }
    let _ = writeln!(
        s,
        "ATE (align {:?}): RMSE {}  mean {}  median {}  max {}  over {} pairs",
        r.align,
        f(r.ate.rmse),
        f(r.ate.mean),
        f(r.ate.median),
        f(r.ate.max),
        r.ate.count
    );
    let _ = writeln!(
        s,
        "rotation error (deg): mean {}  median {}  max {}",
        f(r.rotation_error_deg.mean),
        f(r.rotation_error_deg.median),
        f(r.rotation_error_deg.max)
    );
    let _ = writeln!(
        s,
        "RPE over Δ{} frames ({} pairs): translation RMSE {}  rotation mean {}°",
        r.rpe.delta,
        r.rpe.pairs,
        f(r.rpe.translation.rmse),
        f(r.rpe.rotation_deg.mean)
    );
    s
}

/// The top-down plot of a report: both trajectories projected on the two principal directions
/// of A's camera centres (for a walk, the floor plane), B after alignment and coloured by error.
pub fn plot(report: &CompareReport, unit: &str) -> crate::report::svg::TrajectoryPlot {
    use crate::report::svg::{Track, TrajectoryPlot};
    let pts: Vec<Vector3<f64>> =
        report.a_tracks.iter().flat_map(|(_, t)| t.iter().map(|p| Vector3::new(p[0], p[1], p[2]))).collect();
    let mu = if pts.is_empty() { Vector3::zeros() } else { pts.iter().sum::<Vector3<f64>>() / pts.len() as f64 };
    let mut cov = nalgebra::Matrix3::zeros();
    for p in &pts {
        cov += (p - mu) * (p - mu).transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (e1, e2) = if pts.len() >= 3 {
        let e1: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        let e3: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
        // Right-handed view, looking down the least-spread axis.
        (e1, e3.cross(&e1))
    } else {
        (Vector3::x(), Vector3::y())
    };
    let proj = |p: &[f64; 3]| {
        let d = Vector3::new(p[0], p[1], p[2]) - mu;
        [d.dot(&e1), d.dot(&e2)]
    };
    let a_tracks = report
        .a_tracks
        .iter()
        .map(|(name, t)| Track { label: name.clone(), points: t.iter().map(proj).collect(), errors: None })
        .collect();
    let mut b_tracks: Vec<Track> = Vec::new();
    let mut rows: Vec<&FrameRow> = report.rows.iter().filter(|r| r.b_center.is_some()).collect();
    rows.sort_by(|x, y| {
        (&x.b_submodel, &x.a_submodel, x.frame, &x.name).cmp(&(&y.b_submodel, &y.a_submodel, y.frame, &y.name))
    });
    for r in rows {
        let label = if report.a.submodels.len() > 1 {
            format!("{} (on A:{})", r.b_submodel, r.a_submodel)
        } else {
            r.b_submodel.clone()
        };
        if b_tracks.last().is_none_or(|t| t.label != label) {
            b_tracks.push(Track { label, points: Vec::new(), errors: Some(Vec::new()) });
        }
        let t = b_tracks.last_mut().unwrap();
        t.points.push(proj(&r.b_center.unwrap()));
        t.errors.as_mut().unwrap().push(r.position_error.unwrap_or(f64::NAN));
    }
    let fmt = |v: Option<f64>| v.map_or("-".into(), |x| format!("{x:.4}"));
    TrajectoryPlot {
        title: format!(
            "Top-down view, B aligned to A ({:?}): ATE RMSE {} {unit}, {} frames in both",
            report.align,
            fmt(report.ate.rmse),
            report.posed_in_both
        ),
        a_label: report.a.path.display().to_string(),
        b_label: report.b.path.display().to_string(),
        unit: unit.to_string(),
        a_tracks,
        b_tracks,
    }
}
