//! Two sets of camera poses against each other, each side any pose file this tool reads
//! (docs/poses.md: COLMAP models or `sparse/` folders, our poses JSON, the authors' JSON, the
//! Ego4D npy pair, TUM trajectories, `name X Y Z` centre lists). Frames are matched by image
//! name or video frame index; each pair of sub-models (`A`'s group × `B`'s group) gets its own
//! alignment `a_from_b` (similarity, rigid, or none; robust when `max_error` is given), and the
//! report gives absolute trajectory error of the camera centres, rotation error, relative pose
//! error over a frame delta (both skipped where a side has centres only), per sub-model and
//! overall, plus points and reprojection error where both sides are COLMAP models.

mod align;
mod output;
mod report;
mod side;

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;

use serde::Serialize;

use crate::geometry::Sim3;
use crate::geometry::robust::ErrorStats;
use crate::register::TransformJson;

pub use align::match_entries;
pub use output::{plot, summary_text, write_per_frame_csv};
pub use report::{AlignmentJson, CompareReport, FrameRow, GroupReport, RpeStats, SideSummary};
pub use side::{Entry, LoadOptions, Side, SideKind, read_side};

#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Poses(#[from] crate::poses::PoseError),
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

/// The errors of every aligned group, pooled for the overall figures.
#[derive(Default)]
struct Pooled {
    pos: Vec<f64>,
    pos_inliers: Vec<f64>,
    rot: Vec<f64>,
    rpe_t: Vec<f64>,
    rpe_r: Vec<f64>,
    unaligned: usize,
}

fn rpe_stats(delta: usize, t: &[f64], r: &[f64]) -> RpeStats {
    RpeStats { delta, pairs: t.len(), translation: ErrorStats::of(t), rotation_deg: ErrorStats::of(r) }
}

/// One matched frame of a group pair, with B moved by `s` when the pair is aligned.
fn frame_row(a: &Side, b: &Side, names: (&str, &str), (i, j): (usize, usize), s: Option<(&Sim3, bool)>) -> FrameRow {
    let (ea, eb) = (&a.records[i], &b.records[j]);
    let c = ea.center;
    let (pos, rot, bc, inl) = match s {
        Some((s, inl)) => {
            let moved = eb.cam_from_world.map(|p| s.transform_cam_from(&p));
            let bc = moved.map_or_else(|| s.transform_point(&eb.center), |m| m.center());
            let rot = ea.cam_from_world.zip(moved).map(|(pa, m)| pa.rotation.angle_to(&m.rotation).to_degrees());
            (Some((bc - c).norm()), rot, Some([bc.x, bc.y, bc.z]), inl)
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
        a_submodel: names.0.to_string(),
        b_submodel: names.1.to_string(),
        aligned: s.is_some(),
        inlier: inl,
        position_error: pos,
        rotation_error_deg: rot,
        a_center: [c.x, c.y, c.z],
        b_center: bc,
    }
}

/// Aligns and measures one group pair, adding its rows and errors to the pooled ones.
fn group_pair(
    a: &Side,
    b: &Side,
    (ga, gb): (usize, usize),
    gp: &[(usize, usize)],
    opts: &CompareOptions,
    rows: &mut Vec<FrameRow>,
    pooled: &mut Pooled,
) -> GroupReport {
    let ca: Vec<_> = gp.iter().map(|&(i, _)| a.records[i].center).collect();
    let cb: Vec<_> = gp.iter().map(|&(_, j)| b.records[j].center).collect();
    let names = (a.groups[ga].as_str(), b.groups[gb].as_str());
    let mut g = GroupReport {
        a_submodel: names.0.to_string(),
        b_submodel: names.1.to_string(),
        pairs: gp.len(),
        alignment: None,
        a_from_b: None,
        reason: None,
        ate: ErrorStats::default(),
        rotation_error_deg: ErrorStats::default(),
        rpe: rpe_stats(opts.delta, &[], &[]),
    };
    match align::align_pairs(&ca, &cb, opts) {
        Err(reason) => {
            g.reason = Some(reason);
            pooled.unaligned += gp.len();
            rows.extend(gp.iter().map(|&p| frame_row(a, b, names, p, None)));
        }
        Ok((s, inl)) => {
            let (mut pos, mut rot) = (Vec::new(), Vec::new());
            for (&p, &is_in) in gp.iter().zip(&inl) {
                let r = frame_row(a, b, names, p, Some((&s, is_in)));
                let e = r.position_error.unwrap_or(f64::NAN);
                pos.push(e);
                rot.extend(r.rotation_error_deg);
                if is_in {
                    pooled.pos_inliers.push(e);
                }
                rows.push(r);
            }
            let (rt, rr) = align::rpe(gp, a, b, &s, opts.delta);
            g.rpe = rpe_stats(opts.delta, &rt, &rr);
            g.ate = ErrorStats::of(&pos);
            g.rotation_error_deg = ErrorStats::of(&rot);
            g.alignment = Some(AlignmentJson {
                a_from_b: TransformJson::from(&s),
                pairs: gp.len(),
                inliers: inl.iter().filter(|x| **x).count(),
            });
            g.a_from_b = Some(s);
            pooled.pos.extend(pos);
            pooled.rot.extend(rot);
            pooled.rpe_t.extend(rt);
            pooled.rpe_r.extend(rr);
        }
    }
    g
}

/// Every posed centre of A, per A group, in frame order (for the plot).
fn a_tracks(a: &Side) -> Vec<(String, Vec<[f64; 3]>)> {
    let mut tracks: Vec<(String, Vec<[f64; 3]>)> = a.groups.iter().map(|g| (g.clone(), Vec::new())).collect();
    let mut order: Vec<usize> = (0..a.records.len()).collect();
    order.sort_by_key(|&i| (a.records[i].frame, a.records[i].name.clone()));
    for i in order {
        let c = a.records[i].center;
        tracks[a.records[i].group].1.push([c.x, c.y, c.z]);
    }
    tracks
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
    let mut groups: BTreeMap<(usize, usize), Vec<(usize, usize)>> = Default::default();
    for &(i, j) in &pairs {
        groups.entry((a.records[i].group, b.records[j].group)).or_default().push((i, j));
    }
    let mut rows = Vec::new();
    let mut pooled = Pooled::default();
    let reports: Vec<GroupReport> =
        groups.iter().map(|(&g, gp)| group_pair(a, b, g, gp, opts, &mut rows, &mut pooled)).collect();
    let in_a: HashSet<usize> = pairs.iter().map(|p| p.0).collect();
    let single = (reports.len() == 1).then(|| reports[0].alignment.clone()).flatten();
    Ok(CompareReport {
        a: report::summary(a),
        b: report::summary(b),
        matched_by: how.into(),
        posed_in_both: pairs.len(),
        only_in_a: a.records.len() - in_a.len(),
        only_in_b: b.records.len() - pairs.len(),
        align: opts.align,
        max_error: opts.max_error,
        alignment: single,
        ate: ErrorStats::of(&pooled.pos),
        ate_inliers: ErrorStats::of(&pooled.pos_inliers),
        rotation_error_deg: ErrorStats::of(&pooled.rot),
        rpe: rpe_stats(opts.delta, &pooled.rpe_t, &pooled.rpe_r),
        unaligned_pairs: pooled.unaligned,
        groups: reports,
        rows,
        a_tracks: a_tracks(a),
    })
}
