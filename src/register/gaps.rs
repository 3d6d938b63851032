//! Poses for the frames between (`register --fill-gaps N`): a frame that no source posed gets a
//! world pose interpolated between the nearest posed frames before and after it, when the gap
//! between them holds at most `N` unposed frames and both ends belong to the same run of poses
//! — one registered sub-model, or the reference — or, where the nearest posed frames on one
//! side are reference frames COLMAP did not register, when frames of one sub-model lie on both
//! sides within `N` frames with only reference frames between (the sub-model's own poses are
//! the ends, never the reference's). By default ([`GapMotion::Cubic`]) rotation and centre
//! follow a cubic Hermite curve in time (`t = (f − a) / (b − a)`) that keeps the velocities of
//! the posed frames just outside the gap — a head turn starts and stops smoothly, so a gap
//! inside one is not a constant-velocity motion; [`GapMotion::Linear`] is SLERP and a straight
//! line. docs/register.md has the measured error by gap length behind [`DEFAULT_FILL_GAPS`].
//!
//! A real pose always wins (only frames without any pose are filled). A gap is not filled
//! across a sub-model boundary (ends from two sub-models, or a sub-model and the reference:
//! their scales and drifts differ) nor at a scale break: when the centre's step per frame
//! across the gap is more than [`BREAK_FACTOR`] times the median step of the posed frames just
//! before and after it (and more than [`BREAK_FLOOR_M`] per frame), the ends do not describe one
//! smooth motion and a straight line between them would be a guess; nor inside a fast head
//! turn, when the ends turn by more than [`MAX_TURN_DEG_PER_FRAME`] per frame.
//!
//! The same module says why each frame left without a pose has none ([`Unposed`]), which
//! `localize` reports for query frames.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::geometry::Rigid3;
use crate::geometry::robust::median_in_place as median;
use crate::poses::{FramePose, INTERPOLATED, PoseTable, Unposed};

/// The gap length `--fill-gaps` uses when given without a number: the largest gap whose
/// median rotation error stays ≤ 5° on the hard VQ3D suite's registered models, where the gaps
/// are where COLMAP failed (`cargo bench --bench vq3d_suite`, its gap study; docs/register.md).
pub const DEFAULT_FILL_GAPS: usize = 4;
/// [`DEFAULT_FILL_GAPS`] as the command line's `--fill-gaps` default.
pub const DEFAULT_FILL_GAPS_ARG: &str = "4";
/// A gap's centre step per frame above this many times the neighbours' median step is a break.
pub const BREAK_FACTOR: f64 = 3.0;
/// Steps below this (metres per frame) are never a break (a camera that stood still).
pub const BREAK_FLOOR_M: f64 = 0.02;
/// A gap whose ends turn by more than this many degrees per frame (the ends' rotation apart
/// over their distance in frames) is inside a fast head turn and not filled: how the head
/// moved between the ends is unknown (a whip, then a hold), and interpolating it was off by
/// 7–8° median on the hard suite's gaps of 2 and 4 frames; 10°/frame is 50°/s at 5 fps, well
/// above a walk's turning (docs/register.md; `cargo bench --bench vq3d_suite`).
pub const MAX_TURN_DEG_PER_FRAME: f64 = 10.0;
/// How many frames on each side give the neighbours' median step.
const BREAK_CONTEXT: usize = 5;

/// The run of poses a posed frame belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Segment {
    Reference,
    Submodel(usize),
}

/// What gap filling did (`registration.json`'s `gaps`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GapReport {
    /// The longest gap filled (unposed frames between two posed ones).
    pub max_gap: usize,
    pub motion: GapMotion,
    pub gaps_filled: usize,
    pub frames_filled: usize,
    /// Gaps left unposed: longer than `max_gap`, across a boundary, at a scale break.
    pub gaps_too_long: usize,
    pub gaps_across_boundary: usize,
    pub gaps_at_scale_break: usize,
    /// Gaps left unposed because their ends turn faster than [`MAX_TURN_DEG_PER_FRAME`].
    pub gaps_in_fast_turns: usize,
    /// Interpolated frames by the length of their gap.
    pub frames_by_gap_length: BTreeMap<usize, usize>,
    /// Frames of longer gaps posed from verified image pairs (`--database`, [`super::pairs`]);
    /// not in the counts above.
    pub from_pairs: usize,
}

/// How the poses of a gap move between its two ends (`register --gap-motion`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum GapMotion {
    /// Constant velocity: rotation by SLERP, centre on the straight line.
    Linear,
    /// Cubic Hermite in rotation and centre: the curve leaves and reaches the ends with the
    /// velocities of the posed frames one frame beyond them (same run), so a head turn that
    /// starts or stops inside the gap is followed; an end without such a neighbour uses the
    /// straight chord's velocity. Exact on a uniform motion and on a smoothstep turn.
    #[default]
    Cubic,
}

/// The posed frames around a gap: its two ends `a` (t = 0) and `b` (t = 1), `span` frames apart,
/// and the frames of the same run one frame before `a` and one after `b` where posed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GapEnds {
    pub before: Option<Rigid3>,
    pub a: Rigid3,
    pub b: Rigid3,
    pub after: Option<Rigid3>,
    pub span: usize,
}

impl GapEnds {
    /// `cam_from_world` at `t ∈ [0, 1]`. `None` when the end rotations are half a turn apart
    /// (no unique shortest path).
    pub fn at(&self, motion: GapMotion, t: f64) -> Option<Rigid3> {
        match motion {
            GapMotion::Linear => interpolate(&self.a, &self.b, t),
            GapMotion::Cubic => self.cubic(t),
        }
    }

    fn cubic(&self, t: f64) -> Option<Rigid3> {
        let span = self.span as f64;
        let rel = self.a.rotation.inverse() * self.b.rotation;
        if rel.angle() > std::f64::consts::PI - 1e-6 {
            return None;
        }
        // The rotation as R(t) = R_a · exp(r(t)): r(0) = 0, r(1) = d, and r's derivative at the
        // ends is the neighbours' angular velocity per frame times the span (at t = 1 through
        // the inverse right Jacobian of d, which is what exp's derivative there needs).
        let d = rel.scaled_axis();
        let m0 = self.before.map(|p| (p.rotation.inverse() * self.a.rotation).scaled_axis() * span);
        let m1 = self
            .after
            .map(|p| inverse_right_jacobian(&d) * (self.b.rotation.inverse() * p.rotation).scaled_axis() * span);
        let (ca, cb) = (self.a.center(), self.b.center());
        let chord = cb - ca;
        let v0 = self.before.map(|p| (ca - p.center()) * span);
        let v1 = self.after.map(|p| (p.center() - cb) * span);
        // Fritsch–Carlson: a tangent longer than three chords makes the curve overshoot its
        // ends, which a velocity measured one frame away overstates at the start of a turn;
        // and a neighbour's step far longer than that is a jump, not a velocity.
        let limit = |m: Option<Vector3<f64>>, chord: Vector3<f64>, floor: f64| -> Vector3<f64> {
            let cap = 3.0 * chord.norm().max(floor);
            match m {
                Some(m) if m.norm() <= cap => m,
                Some(m) if m.norm() <= BREAK_FACTOR * cap => m * (cap / m.norm()),
                _ => chord,
            }
        };
        let (m0, m1) = (limit(m0, d, 0.0), limit(m1, d, 0.0));
        let (v0, v1) = (limit(v0, chord, BREAK_FLOOR_M * span), limit(v1, chord, BREAK_FLOOR_M * span));
        let (h00, h01, h10, h11) = hermite(t);
        let rotation = self.a.rotation * UnitQuaternion::from_scaled_axis(d * h01 + m0 * h10 + m1 * h11);
        let center = ca * h00 + cb * h01 + v0 * h10 + v1 * h11;
        Some(Rigid3::new(rotation, -(rotation * center)))
    }
}

/// The cubic Hermite basis at `t`: weights of the start value, end value, start and end tangent.
fn hermite(t: f64) -> (f64, f64, f64, f64) {
    let (t2, t3) = (t * t, t * t * t);
    (2.0 * t3 - 3.0 * t2 + 1.0, -2.0 * t3 + 3.0 * t2, t3 - 2.0 * t2 + t, t3 - t2)
}

/// `J_r⁻¹(φ)`: maps a right perturbation `exp(φ)·exp(δ)` to the change of φ.
fn inverse_right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = phi.cross_matrix();
    if theta < 1e-6 {
        return Matrix3::identity() + k * 0.5;
    }
    let c = 1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin());
    Matrix3::identity() + k * 0.5 + k * k * c
}

/// `cam_from_world` at `t ∈ [0, 1]` between `a` (t = 0) and `b` (t = 1): rotation by SLERP,
/// centre on the straight line. `None` when the rotations are half a turn apart (no unique
/// shortest path).
pub fn interpolate(a: &Rigid3, b: &Rigid3, t: f64) -> Option<Rigid3> {
    let rotation = a.rotation.try_slerp(&b.rotation, t, 1e-9)?;
    let center = a.center().lerp(&b.center(), t);
    Some(Rigid3::new(rotation, -(rotation * center)))
}

/// A frame's pose in the run it belongs to: a good reference pose, or the pose its sub-model
/// gives it in the world frame (which may differ from the table's where the reference wins).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunPose {
    pub segment: Segment,
    pub cam_from_world: Rigid3,
}

/// The median centre step of consecutive frames of `seg` in `range`.
fn median_step(runs: &[Option<RunPose>], seg: Segment, range: std::ops::Range<usize>) -> Option<f64> {
    let of = |f: usize| runs.get(f).copied().flatten().filter(|r| r.segment == seg);
    let mut steps: Vec<f64> = range
        .filter_map(|f| Some((of(f + 1)?.cam_from_world.center() - of(f)?.cam_from_world.center()).norm()))
        .collect();
    median(&mut steps)
}

/// Whether the motion across the gap `a..b` jumps compared with the motion around it.
pub(super) fn is_break(runs: &[Option<RunPose>], seg: Segment, a: usize, b: usize) -> bool {
    let (Some(pa), Some(pb)) = (runs[a], runs[b]) else { return true };
    let step = (pb.cam_from_world.center() - pa.cam_from_world.center()).norm() / (b - a) as f64;
    let before = median_step(runs, seg, a.saturating_sub(BREAK_CONTEXT)..a);
    let after = median_step(runs, seg, b..b + BREAK_CONTEXT);
    let around = match (before, after) {
        (Some(x), Some(y)) => x.max(y),
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => return false,
    };
    step > BREAK_FLOOR_M && step > BREAK_FACTOR * around
}

/// The nearest sub-model frame from `from` in the direction `step` (±1) with only unposed or
/// reference frames on the way, at most `reach` frames away.
fn nearest_submodel(
    poses: &PoseTable,
    runs: &[Option<RunPose>],
    from: usize,
    step: isize,
    reach: usize,
) -> Option<usize> {
    let mut f = from;
    for _ in 0..=reach {
        match runs.get(f).copied().flatten() {
            Some(RunPose { segment: Segment::Submodel(_), .. }) => return Some(f),
            Some(RunPose { segment: Segment::Reference, .. }) => {}
            // A pose of no run (a reference pose the filter rejected) ends the search.
            None if poses.get(f).is_some() => return None,
            None => {}
        }
        f = f.checked_add_signed(step).filter(|&g| g < runs.len())?;
    }
    None
}

/// The nearest frames of one sub-model at or before `before` and at or after `after`, with only
/// unposed or reference frames between them and at most `max_gap` frames between the two.
pub(super) fn submodel_ends(
    poses: &PoseTable,
    runs: &[Option<RunPose>],
    before: usize,
    after: usize,
    max_gap: usize,
) -> Option<(usize, usize)> {
    let l = nearest_submodel(poses, runs, before, -1, max_gap)?;
    let r = nearest_submodel(poses, runs, after, 1, max_gap)?;
    let seg = |f: usize| runs[f].map(|p| p.segment);
    (seg(l) == seg(r) && r - l - 1 <= max_gap).then_some((l, r))
}

/// Fills every run of unposed frames whose nearest posed frames on both sides are good poses
/// of the same segment at most `max_gap` frames apart (frames between them), or, failing that,
/// whose nearest frames of one sub-model on both sides are, with only reference frames beside
/// it in between (COLMAP left out frames the baseline posed; the sub-model's own poses are
/// the ends, never the reference's). `runs[f]` is the run frame `f`'s pose belongs to (`None`
/// for none: a pose of no run ends a gap unfilled). Interpolated poses are `good` with source
/// [`INTERPOLATED`] and their gap length (the frames between the two ends) in the table.
pub fn fill_gaps(poses: &mut PoseTable, runs: &[Option<RunPose>], max_gap: usize, motion: GapMotion) -> GapReport {
    let mut report = GapReport { max_gap, motion, ..Default::default() };
    let n = poses.len().min(runs.len());
    let posed: Vec<usize> = (0..n).filter(|&f| poses.get(f).is_some()).collect();
    let mut fills = Vec::new();
    for w in posed.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b - a == 1 {
            continue;
        }
        let run = |f: usize| runs[f].map(|r| r.segment);
        let direct = run(a).is_some() && run(a) == run(b);
        let ends =
            if direct && b - a - 1 <= max_gap { Some((a, b)) } else { submodel_ends(poses, runs, a, b, max_gap) };
        let Some((l, r)) = ends else {
            if direct {
                report.gaps_too_long += 1;
            } else {
                report.gaps_across_boundary += 1;
            }
            continue;
        };
        if is_break(runs, runs[l].unwrap().segment, l, r) {
            report.gaps_at_scale_break += 1;
            continue;
        }
        let (pl, pr) = (runs[l].unwrap().cam_from_world, runs[r].unwrap().cam_from_world);
        if pl.rotation.angle_to(&pr.rotation).to_degrees() > MAX_TURN_DEG_PER_FRAME * (r - l) as f64 {
            report.gaps_in_fast_turns += 1;
            continue;
        }
        fills.push((l, r, a + 1..b));
    }
    for (l, r, inner) in fills {
        let ends = run_ends(runs, l, r);
        let gap = r - l - 1;
        let filled: Option<Vec<Rigid3>> =
            inner.clone().map(|f| ends.at(motion, (f - l) as f64 / (r - l) as f64)).collect();
        let Some(filled) = filled else {
            report.gaps_at_scale_break += 1;
            continue;
        };
        let count = filled.len();
        for (f, p) in inner.zip(filled) {
            poses.set(f, FramePose { cam_from_world: p, good: true, source: INTERPOLATED.into() });
            poses.interpolated_gap.insert(f, gap);
        }
        report.gaps_filled += 1;
        report.frames_filled += count;
        *report.frames_by_gap_length.entry(gap).or_default() += count;
    }
    report
}

/// The ends of the gap between the posed frames `l` and `r` of one run, with the run's frames
/// just outside them.
fn run_ends(runs: &[Option<RunPose>], l: usize, r: usize) -> GapEnds {
    let pose = |f: usize| runs[f].unwrap();
    let seg = pose(l).segment;
    let of = |f: Option<usize>| -> Option<Rigid3> {
        f.and_then(|f| runs.get(f).copied().flatten()).filter(|p| p.segment == seg).map(|p| p.cam_from_world)
    };
    GapEnds {
        before: of(l.checked_sub(1)),
        a: pose(l).cam_from_world,
        b: pose(r).cam_from_world,
        after: of(Some(r + 1)),
        span: r - l,
    }
}

/// Records why each frame of `poses` without a pose has none: an image of an unregistered
/// sub-model (`in_unregistered[f]`), else left outside the filled gaps (when gap filling ran),
/// else not registered.
pub fn mark_unposed(poses: &mut PoseTable, in_unregistered: &[bool], filled: bool) {
    for f in 0..poses.len() {
        if poses.get(f).is_some() {
            continue;
        }
        let why = if in_unregistered.get(f).copied().unwrap_or(false) {
            Unposed::SubmodelUnregistered
        } else if filled {
            Unposed::OutsideGaps
        } else {
            Unposed::Unregistered
        };
        poses.unposed.insert(f, why);
    }
}

/// Error of one gap length: interpolating across every gap of that length cut out of `truth`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GapError {
    pub gap: usize,
    /// Interpolated frames measured.
    pub frames: usize,
    pub rotation_median_deg: f64,
    pub rotation_p90_deg: f64,
    pub center_median_m: f64,
    pub center_p90_m: f64,
}

/// For each gap length: cut every window of `gap` frames (stepping by `stride`) out of a fully
/// posed trajectory, interpolate it from the two frames around it and compare with the truth.
pub fn error_by_gap_length(truth: &PoseTable, gaps: &[usize], stride: usize, motion: GapMotion) -> Vec<GapError> {
    let q = |v: &mut Vec<f64>, p: f64| -> f64 {
        v.sort_by(f64::total_cmp);
        v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN)
    };
    let mut rows = Vec::new();
    for &gap in gaps {
        let (mut rot, mut cen) = (Vec::new(), Vec::new());
        let mut a = 0;
        while a + gap + 1 < truth.len() {
            let b = a + gap + 1;
            if let (Some(pa), Some(pb)) = (truth.pose(a, false), truth.pose(b, false)) {
                let ends = GapEnds {
                    before: a.checked_sub(1).and_then(|f| truth.pose(f, false)).copied(),
                    a: *pa,
                    b: *pb,
                    after: truth.pose(b + 1, false).copied(),
                    span: b - a,
                };
                for f in a + 1..b {
                    let (Some(t), Some(p)) = (truth.pose(f, false), ends.at(motion, (f - a) as f64 / (b - a) as f64))
                    else {
                        continue;
                    };
                    rot.push(crate::geometry::rotation_angle_deg(&(t.rotation * p.rotation.inverse())));
                    cen.push((t.center() - p.center()).norm());
                }
            }
            a += stride.max(1);
        }
        rows.push(GapError {
            gap,
            frames: rot.len(),
            rotation_median_deg: q(&mut rot, 0.5),
            rotation_p90_deg: q(&mut rot, 0.9),
            center_median_m: q(&mut cen, 0.5),
            center_p90_m: q(&mut cen, 0.9),
        });
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(axis_angle: Vector3<f64>, center: Vector3<f64>) -> Rigid3 {
        let r = UnitQuaternion::from_scaled_axis(axis_angle);
        Rigid3::new(r, -(r * center))
    }

    fn table(poses: &[(usize, Rigid3, &str)], n: usize) -> PoseTable {
        let mut t = PoseTable::with_len(n);
        for (f, p, s) in poses {
            t.set(*f, FramePose { cam_from_world: *p, good: true, source: s.to_string() });
        }
        t
    }

    /// The run of each posed frame of `t`: `seg(f)`, with the table's pose.
    fn runs(t: &PoseTable, seg: impl Fn(usize) -> Segment) -> Vec<Option<RunPose>> {
        (0..t.len()).map(|f| t.get(f).map(|p| RunPose { segment: seg(f), cam_from_world: p.cam_from_world })).collect()
    }

    fn close(a: &Rigid3, b: &Rigid3) -> bool {
        (a.to_matrix3x4() - b.to_matrix3x4()).norm() < 1e-9
    }

    #[test]
    fn the_command_line_default_is_the_constant() {
        assert_eq!(DEFAULT_FILL_GAPS_ARG.parse::<usize>().unwrap(), DEFAULT_FILL_GAPS);
    }

    #[test]
    fn a_constant_pose_is_kept_exactly() {
        let p = pose(Vector3::new(0.3, -0.2, 1.1), Vector3::new(1.0, 2.0, -0.5));
        let mut t = table(&[(2, p, "submodel:0"), (9, p, "submodel:0")], 12);
        let seg = runs(&t, |_| Segment::Submodel(0));
        let r = fill_gaps(&mut t, &seg, 8, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.frames_filled), (1, 6));
        for f in 3..9 {
            assert!(close(t.pose(f, true).unwrap(), &p), "frame {f}");
            assert_eq!((t.gap_of(f), t.get(f).unwrap().source.as_str()), (Some(6), INTERPOLATED));
        }
        assert!(t.get(1).is_none() && t.get(10).is_none(), "nothing outside the two ends");
        assert!(close(t.pose(2, true).unwrap(), &p) && t.gap_of(2).is_none(), "real poses stay real");
    }

    #[test]
    fn a_uniform_rotation_and_walk_is_exact_in_both_motions() {
        // Truth: constant angular velocity about a fixed axis, constant velocity of the centre.
        let axis = Vector3::new(0.2, 1.0, -0.3).normalize();
        let truth = |f: usize| pose(axis * (0.05 * f as f64), Vector3::new(0.1, 0.0, 0.03) * f as f64);
        for motion in [GapMotion::Linear, GapMotion::Cubic] {
            let mut t = table(&[(0, truth(0), "reference"), (1, truth(1), "reference"), (8, truth(8), "reference")], 9);
            let seg = runs(&t, |_| Segment::Reference);
            let r = fill_gaps(&mut t, &seg, 6, motion);
            assert_eq!((r.frames_filled, r.motion), (6, motion));
            for f in 2..8 {
                assert!(close(t.pose(f, true).unwrap(), &truth(f)), "{motion:?}: frame {f}");
            }
            let e = error_by_gap_length(&PoseTable { frames: t.frames.clone(), ..Default::default() }, &[3], 1, motion);
            assert!(e[0].rotation_median_deg < 1e-6 && e[0].center_median_m < 1e-9, "{motion:?}: {e:?}");
        }
    }

    /// A camera walking along x that whips its head `amp` about a tilted axis over frames
    /// `s..=s + len` with a smoothstep, the way synth's fast turns (and heads) move.
    fn whip(f: usize, s: usize, len: usize, amp: f64) -> Rigid3 {
        let x = ((f as f64 - s as f64) / len as f64).clamp(0.0, 1.0);
        let tilt = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 0.0, 0.1));
        let yaw = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, amp * x * x * (3.0 - 2.0 * x), 0.0));
        let r = tilt * yaw;
        Rigid3::new(r, -(r * Vector3::new(0.05 * f as f64, 0.0, 0.0)))
    }

    fn rotation_error_deg(a: &Rigid3, b: &Rigid3) -> f64 {
        crate::geometry::rotation_angle_deg(&(a.rotation * b.rotation.inverse()))
    }

    #[test]
    fn cubic_follows_a_head_turn_that_starts_and_stops_inside_the_gap() {
        // 30° over 4 frames: under MAX_TURN_DEG_PER_FRAME, so the gap is filled.
        let amp = 30f64.to_radians();
        let truth = |f: usize| whip(f, 10, 4, amp);
        // Posed up to 10 and from 14 on: the whole whip is the gap; the neighbours stand still.
        let rows: Vec<(usize, Rigid3, &str)> = (7..=10).chain(14..=17).map(|f| (f, truth(f), "submodel:0")).collect();
        let t = table(&rows, 18);
        let seg = runs(&t, |_| Segment::Submodel(0));
        let (mut cubic, mut linear) = (t.clone(), t.clone());
        fill_gaps(&mut cubic, &seg, 3, GapMotion::Cubic);
        fill_gaps(&mut linear, &seg, 3, GapMotion::Linear);
        for f in 11..14 {
            let (c, l) = (cubic.pose(f, true).unwrap(), linear.pose(f, true).unwrap());
            assert!(rotation_error_deg(c, &truth(f)) < 1e-6, "frame {f}: cubic is the smoothstep");
            assert!((c.center() - truth(f).center()).norm() < 1e-9, "frame {f}");
            assert!(rotation_error_deg(l, &truth(f)) > 1.0 || f == 12, "frame {f}: linear misses the turn");
        }
        // A gap that ends mid-turn (posed 8 and 12, velocities from 7 and 13): still far closer.
        let rows: Vec<(usize, Rigid3, &str)> = [7, 8, 12, 13].map(|f| (f, truth(f), "submodel:0")).to_vec();
        let t = table(&rows, 18);
        let seg = runs(&t, |_| Segment::Submodel(0));
        let (mut cubic, mut linear) = (t.clone(), t.clone());
        fill_gaps(&mut cubic, &seg, 3, GapMotion::Cubic);
        fill_gaps(&mut linear, &seg, 3, GapMotion::Linear);
        let worst = |p: &PoseTable| {
            (9..12).map(|f| rotation_error_deg(p.pose(f, true).unwrap(), &truth(f))).fold(0.0, f64::max)
        };
        assert!(worst(&cubic) < 0.5 * worst(&linear), "cubic {:.2}° vs linear {:.2}°", worst(&cubic), worst(&linear));
    }

    #[test]
    fn a_gap_inside_a_fast_head_turn_is_not_filled() {
        // 90° over the 4 frames between the ends: 22.5° per frame.
        let truth = |f: usize| whip(f, 10, 4, 90f64.to_radians());
        let rows: Vec<(usize, Rigid3, &str)> = (7..=10).chain(14..=17).map(|f| (f, truth(f), "submodel:0")).collect();
        let mut t = table(&rows, 18);
        let seg = runs(&t, |_| Segment::Submodel(0));
        let r = fill_gaps(&mut t, &seg, 3, GapMotion::Cubic);
        assert_eq!((r.gaps_filled, r.gaps_in_fast_turns), (0, 1), "{r:?}");
        assert!((11..14).all(|f| t.get(f).is_none()));
        mark_unposed(&mut t, &[false; 18], true);
        assert_eq!(t.unposed.get(&12), Some(&Unposed::OutsideGaps));
    }

    #[test]
    fn a_neighbour_that_jumps_gives_no_velocity() {
        let p = |f: usize| pose(Vector3::new(0.0, 0.02 * f as f64, 0.0), Vector3::new(0.01 * f as f64, 0.0, 0.0));
        let ends = GapEnds { before: None, a: p(3), b: p(7), after: None, span: 4 };
        // One frame before the start, 2 m away: a jump, not the camera's velocity.
        let far = pose(Vector3::new(0.0, 0.04, 0.0), Vector3::new(-2.0, 0.0, 0.0));
        let jumped = GapEnds { before: Some(far), ..ends };
        for t in [0.25, 0.5, 0.75] {
            let (a, b) = (ends.at(GapMotion::Cubic, t).unwrap(), jumped.at(GapMotion::Cubic, t).unwrap());
            assert!((a.center() - b.center()).norm() < 1e-9, "t = {t}");
        }
    }

    #[test]
    fn refuses_across_a_model_boundary_a_long_gap_and_a_scale_break() {
        let p = |f: usize| pose(Vector3::new(0.0, 0.01 * f as f64, 0.0), Vector3::new(0.01 * f as f64, 0.0, 0.0));
        // 0..=3 sub-model 0, 6..=9 sub-model 1: the gap 4..=5 lies across the boundary.
        let mut rows: Vec<(usize, Rigid3, &str)> = (0..4).map(|f| (f, p(f), "submodel:0")).collect();
        rows.extend((6..10).map(|f| (f, p(f), "submodel:1")));
        let mut t = table(&rows, 10);
        let seg = runs(&t, |f| Segment::Submodel((f >= 6) as usize));
        let r = fill_gaps(&mut t, &seg, 8, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.gaps_across_boundary), (0, 1));
        assert!(t.get(4).is_none() && t.get(5).is_none());
        // The same gap inside one sub-model is filled, but not when limited to one frame.
        let seg = runs(&t, |_| Segment::Submodel(0));
        let r = fill_gaps(&mut t.clone(), &seg, 1, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.gaps_too_long), (0, 1));
        assert_eq!(fill_gaps(&mut t.clone(), &seg, 2, GapMotion::Linear).frames_filled, 2);
        // A jump of 1 m between frames that otherwise step 1 cm: a break, left alone.
        let jump = pose(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0));
        for f in 6..10 {
            t.set(f, FramePose { cam_from_world: jump.compose(&p(f)), good: true, source: "submodel:0".into() });
        }
        let seg = runs(&t, |_| Segment::Submodel(0));
        let r = fill_gaps(&mut t, &seg, 8, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.gaps_at_scale_break), (0, 1));
        mark_unposed(&mut t, &[false, false, false, false, true, false, false, false, false, false], true);
        assert_eq!(t.unposed.get(&4), Some(&Unposed::SubmodelUnregistered));
        assert_eq!(t.unposed.get(&5), Some(&Unposed::OutsideGaps));
    }

    #[test]
    fn a_sub_model_bridges_reference_frames_with_its_own_poses() {
        // Sub-model 0 poses 0..=3 and 7..=9; the baseline poses 4 and 5 (its poses 1 m off, so
        // that using one as an end would show); 6 has no pose.
        let p = |f: usize| pose(Vector3::new(0.0, 0.02 * f as f64, 0.0), Vector3::new(0.01 * f as f64, 0.0, 0.0));
        let off = |f: usize| pose(Vector3::zeros(), Vector3::new(1.0, 0.0, 0.0)).compose(&p(f));
        let mut rows: Vec<(usize, Rigid3, &str)> = (0..4).chain(7..10).map(|f| (f, p(f), "submodel:0")).collect();
        rows.extend([(4, off(4), "reference"), (5, off(5), "reference")]);
        let t = table(&rows, 10);
        let sub = |f: usize| if f == 4 || f == 5 { Segment::Reference } else { Segment::Submodel(0) };
        let r = fill_gaps(&mut t.clone(), &runs(&t, sub), 2, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.gaps_too_long + r.gaps_across_boundary), (0, 1), "3..=7 holds 3 frames: {r:?}");
        let mut filled = t.clone();
        let r = fill_gaps(&mut filled, &runs(&t, sub), 3, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.frames_filled), (1, 1), "{r:?}");
        let (q3, q7) = (p(3), p(7));
        assert!(close(filled.pose(6, true).unwrap(), &interpolate(&q3, &q7, 0.75).unwrap()), "between 3 and 7");
        assert_eq!(filled.gap_of(6), Some(3));
        assert!(close(filled.pose(4, true).unwrap(), &off(4)), "a real pose always wins");
        // Another sub-model between the ends is a boundary: not filled.
        let other = |f: usize| if f == 5 { Segment::Submodel(1) } else { sub(f) };
        let r = fill_gaps(&mut t.clone(), &runs(&t, other), 3, GapMotion::Linear);
        assert_eq!((r.gaps_filled, r.gaps_across_boundary), (0, 1), "{r:?}");
    }
}
