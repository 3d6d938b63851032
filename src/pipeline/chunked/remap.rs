//! Keyframe windows mapped again where their pieces look bent. With a keyframe stride
//! (`--chunk-stride 2`, `long`) a window's mapper sees every second frame, and where the camera
//! turns or pauses that can leave its model bent: on the 960-frame bench database window 5
//! (frames 447–566, 60 keyframes) came out in one sub-model with every keyframe registered, yet
//! 100–280 mm from the truth in its first and middle stretches and 380–870 mm over its last 20
//! frames (after a similarity of the whole window); mapped over all 120 of its frames it was
//! within 33 mm everywhere (78 s instead of 12 s). The merge shows such a window: its piece
//! shares enough frames with the next window's piece but few of them agree with one similarity
//! ("3 of 15 shared frames agree"), and the merged model that kept the bent piece was 183 mm RMS
//! from the truth where every other model of the clip was within 20 mm.
//!
//! So after a first merge, a window is suspected of a bend ([`suspect_windows`]) when one of its
//! pieces is the side of an edge that carried fewer than [`MIN_AGREEING_SHARE`] of its shared
//! frames with the higher mean reprojection error of the two, and that error is above the median
//! piece's ([`MIN_REFUSED_EDGE_RELATIVE_REPROJ_ERROR`], or for an edge that was joined
//! [`MIN_JOINED_EDGE_RELATIVE_REPROJ_ERROR`]), or when its mean reprojection error is well above
//! the median piece's ([`MAX_RELATIVE_REPROJ_ERROR`]), which finds the bent pieces no edge shows
//! (those that joined nothing). Edges refused for too few shared frames, or for shared frames
//! too close together to fix a scale, are not a disagreement and do not count.
//!
//! A suspected window is mapped again in two steps ([`remap_windows`], each resumable like any
//! window, each followed by a merge):
//! 1. over its keyframes each moved one frame on (`WS/chunks/NNN-other-keyframes/`), at a
//!    keyframe window's cost. Why: the bend is the draw of the frames, not the stretch. On the
//!    bench databases (`cargo bench --bench chunked`, seed 12; same mapper, camera) four of the five bent keyframe
//!    runs came out straight that way: 300 → 23 mm (960 frames, window 5), 479 → 7 mm and
//!    386 → 9 mm (1,920 frames, windows 3 and 16), in 4–12 s of one core, where their
//!    every-frame runs took 15–23 s; window 9 at 1,920 frames stayed bent (1,096 → 1,078 mm),
//!    and its pieces still fitted their observations 1.6× worse than the median;
//! 2. a window still suspected after the merge of step 1 is mapped over every frame of its
//!    stretch (`WS/chunks/NNN-every-frame/`).
//!
//! A run replaces the one before it unless it registers fewer frames: over the other keyframes,
//! under [`MIN_OTHER_KEYFRAMES_REGISTERED_SHARE`] of the keyframe run's count (of its own
//! frames); over every frame, fewer of the run it replaces.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub use super::heuristics::{
    EVERY_FRAME_BA_ITERATIONS, MAX_RELATIVE_REPROJ_ERROR, MIN_AGREEING_SHARE, MIN_JOINED_EDGE_RELATIVE_REPROJ_ERROR,
    MIN_JUDGED_IMAGES, MIN_OTHER_KEYFRAMES_REGISTERED_SHARE, MIN_REFUSED_EDGE_RELATIVE_REPROJ_ERROR,
};
use super::merge::{MergeReport, NO_FRAME_AGREES};
use super::stage::{ChunkedStage, WindowReport};
use super::windows::Window;
use crate::colmap::model::Reconstruction;
use crate::pipeline::error::ReconstructError;
use crate::process::Cancel;

/// How a window that looks bent is mapped again (`report.json`'s `chunked.other_keyframes`
/// and `chunked.every_frame`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RemapKind {
    /// Its keyframes each moved one frame on ([`Window::other_keyframes`]): a keyframe window's
    /// cost, tried first.
    OtherKeyframes,
    /// Every frame of its stretch ([`Window::every_frame`]): about three times that, for a
    /// window still bent over the other keyframes.
    EveryFrame,
}

impl RemapKind {
    fn window(self, w: &Window) -> Window {
        match self {
            RemapKind::OtherKeyframes => w.other_keyframes(),
            RemapKind::EveryFrame => w.every_frame(),
        }
    }

    fn what(self) -> &'static str {
        match self {
            RemapKind::OtherKeyframes => "over its keyframes moved one frame on",
            RemapKind::EveryFrame => "over every frame",
        }
    }
}

/// One window mapped again because it looked bent.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WindowRemap {
    pub window: usize,
    /// The edges that named it (`a – b: k of n shared frames agree`).
    pub edges: Vec<String>,
    /// Its pieces named for their reprojection error (`w/s: … px, r× the median piece's`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pieces: Vec<String>,
    /// Frames the run it would replace registered (in any sub-model).
    pub registered_before: usize,
    /// Frames this run registered: of its own (other keyframes), or of the replaced run's
    /// (every frame, which holds them all).
    pub registered_after: usize,
    /// This run replaced the one before it in the merge.
    pub kept: bool,
    /// This run's record (frames, registered, seconds, log).
    pub run: WindowReport,
}

/// Why a window is mapped again: the edges and the pieces that named it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Suspicion {
    pub edges: Vec<String>,
    pub pieces: Vec<String>,
}

/// A piece's mean reprojection error, as the remap judges it.
#[derive(Clone, Debug, PartialEq)]
pub struct PieceError {
    /// `window/sub`, as in the merge report.
    pub label: String,
    pub images: usize,
    pub mean_reproj_error: Option<f64>,
}

/// The window of a piece label `window/sub`.
fn window_of(label: &str) -> Option<usize> {
    label.split('/').next()?.parse().ok()
}

/// Windows to map again over every frame, with why:
/// - an edge that was fitted and carried fewer than [`MIN_AGREEING_SHARE`] of its shared frames
///   (accepted or not, or none agreed) names the window of the piece with the higher mean
///   reprojection error (both, where either is unknown or they are equal);
/// - a piece of at least [`MIN_JUDGED_IMAGES`] images whose mean reprojection error exceeds
///   [`MAX_RELATIVE_REPROJ_ERROR`] times the median piece's names its window.
pub fn suspect_windows(report: &MergeReport, errors: &[PieceError]) -> BTreeMap<usize, Suspicion> {
    let mut out: BTreeMap<usize, Suspicion> = BTreeMap::new();
    let error_of = |label: &str| errors.iter().find(|p| p.label == label).and_then(|p| p.mean_reproj_error);
    let disagrees = |e: &&super::merge::EdgeReport| {
        let fitted = e.scale.is_some() || e.reason.as_deref() == Some(NO_FRAME_AGREES);
        fitted && (e.inliers as f64) < MIN_AGREEING_SHARE * e.shared_frames as f64
    };
    let mut judged: Vec<f64> =
        errors.iter().filter(|p| p.images >= MIN_JUDGED_IMAGES).filter_map(|p| p.mean_reproj_error).collect();
    let median = crate::geometry::robust::median_in_place(&mut judged).filter(|m| *m > 0.0);
    for e in report.edges.iter().filter(disagrees) {
        let text = format!(
            "{} – {}: {} of {} shared frames agree ({})",
            e.a,
            e.b,
            e.inliers,
            e.shared_frames,
            if e.accepted { "joined" } else { "refused" }
        );
        // Which of the two is bent: the one its observations pull against more.
        let named: Vec<&str> = match (error_of(&e.a), error_of(&e.b)) {
            (Some(a), Some(b)) if a > b => vec![&e.a],
            (Some(a), Some(b)) if b > a => vec![&e.b],
            _ => vec![&e.a, &e.b],
        };
        // The named piece must fit its observations worse than the median piece too; a joined
        // edge is weaker evidence, so by more (`MIN_JOINED_EDGE_RELATIVE_REPROJ_ERROR`,
        // `MIN_REFUSED_EDGE_RELATIVE_REPROJ_ERROR`).
        let factor =
            if e.accepted { MIN_JOINED_EDGE_RELATIVE_REPROJ_ERROR } else { MIN_REFUSED_EDGE_RELATIVE_REPROJ_ERROR };
        let named: Vec<&str> = named
            .into_iter()
            .filter(|p| match (error_of(p), median) {
                (Some(err), Some(m)) => err >= factor * m,
                _ => true,
            })
            .collect();
        for w in named.into_iter().filter_map(window_of) {
            let list = &mut out.entry(w).or_default().edges;
            if !list.contains(&text) {
                list.push(text.clone());
            }
        }
    }
    if let Some(median) = median {
        for p in errors.iter().filter(|p| p.images >= MIN_JUDGED_IMAGES) {
            let (Some(err), Some(w)) = (p.mean_reproj_error, window_of(&p.label)) else { continue };
            tracing::debug!(
                "remap: piece {} ({} images): {err:.3} px, {:.3}× the median",
                p.label,
                p.images,
                err / median
            );
            if err > MAX_RELATIVE_REPROJ_ERROR * median {
                out.entry(w).or_default().pieces.push(format!(
                    "{}: mean reprojection error {err:.3} px over {} images, {:.2}× the median piece's {median:.3} px",
                    p.label,
                    p.images,
                    err / median
                ));
            }
        }
    }
    out
}

/// Of `names` (clip frame names), how many any of `subs` holds.
fn frames_registered(subs: &[(String, Reconstruction)], names: &[String]) -> usize {
    let held: std::collections::HashSet<&str> =
        subs.iter().flat_map(|(_, m)| m.images.values().map(|im| im.name.as_str())).collect();
    names.iter().filter(|n| held.contains(n.as_str())).count()
}

/// Maps each of `suspects`' windows again the `kind` way and puts the kept runs in place of the
/// runs `windows` holds for them.
pub async fn remap_windows(
    stage: &ChunkedStage,
    windows: &mut [WindowReport],
    suspects: &BTreeMap<usize, Suspicion>,
    kind: RemapKind,
    cancel: &Cancel,
) -> Result<Vec<WindowRemap>, ReconstructError> {
    let all = stage.windows();
    let todo: Vec<_> = suspects.keys().filter_map(|&i| all.get(i)).map(|w| kind.window(w)).collect();
    if todo.is_empty() {
        return Ok(Vec::new());
    }
    tracing::warn!(
        "chunks: window(s) {} look bent (a piece disagrees with a neighbour's on their shared frames, or its observations pull against it); mapping them again {}",
        suspects.keys().map(|i| i.to_string()).collect::<Vec<_>>().join(", "),
        kind.what()
    );
    // Windows after the first keep window 0's camera, which the database holds only while
    // windows map.
    stage.apply_camera()?;
    let runs = super::stage::map_all(stage, todo, cancel, |_| {}).await;
    stage.restore_camera()?;
    let mut out = Vec::new();
    for run in runs? {
        let i = run.index;
        let Some(pos) = windows.iter().position(|r| r.index == i) else { continue };
        let Some(current) = stage.run_of(&all, &windows[pos]) else { continue };
        let current_names = stage.window_names(&current);
        let before = frames_registered(&super::stage::read_window(stage, &windows[pos])?, &current_names);
        let subs = super::stage::read_window(stage, &run)?;
        // Over every frame: kept unless it registers fewer of the replaced run's frames (in any
        // sub-model: a bent window at 1,920 frames came out over every frame in three straight
        // sub-models, the largest holding one keyframe fewer than the bent keyframe run's
        // largest). Over the other keyframes: of its own frames, at least
        // `MIN_OTHER_KEYFRAMES_REGISTERED_SHARE` of what the keyframe run registered.
        let (after, kept) = match kind {
            RemapKind::EveryFrame => {
                let after = frames_registered(&subs, &current_names);
                (after, after >= before && after > 0)
            }
            RemapKind::OtherKeyframes => {
                let after = frames_registered(&subs, &stage.window_names(&kind.window(&all[i])));
                (after, after > 0 && after as f64 >= MIN_OTHER_KEYFRAMES_REGISTERED_SHARE * before as f64)
            }
        };
        tracing::info!(
            "chunks: window {i} {}: {}/{} frames in {} sub-model(s), {after} registered against {before} before; {}",
            kind.what(),
            run.registered,
            run.frames,
            run.submodels,
            if kept { "kept" } else { "the run before kept" }
        );
        if kept {
            windows[pos] = run.clone();
        }
        let why = suspects.get(&i).cloned().unwrap_or_default();
        out.push(WindowRemap {
            window: i,
            edges: why.edges,
            pieces: why.pieces,
            registered_before: before,
            registered_after: after,
            kept,
            run,
        });
    }
    out.sort_by_key(|r| r.window);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::chunked::merge::EdgeReport;

    fn edge(a: &str, b: &str, shared: usize, inliers: usize, accepted: bool, fitted: bool) -> EdgeReport {
        EdgeReport {
            a: a.into(),
            b: b.into(),
            shared_frames: shared,
            inliers,
            accepted,
            centre_rms_rel: fitted.then_some(0.001),
            rotation_median_deg: fitted.then_some(0.1),
            scale: fitted.then_some(1.3),
            reason: (!accepted).then(|| "why".into()),
        }
    }

    fn err(label: &str, images: usize, e: f64) -> PieceError {
        PieceError { label: label.into(), images, mean_reproj_error: Some(e) }
    }

    #[test]
    fn fitted_edges_carrying_under_three_quarters_of_their_shared_frames_name_a_window() {
        let mut none_agree = edge("17/1", "18/0.0", 13, 0, false, false);
        none_agree.reason = Some(NO_FRAME_AGREES.into());
        let report = MergeReport {
            edges: vec![
                edge("4/0", "5/0", 15, 15, true, true),
                // Fitted, refused: 3 of 15 agree. Without reprojection errors both are named.
                edge("5/0", "6/0", 15, 3, false, true),
                // Too few shared frames, or too close together: no fit, no disagreement.
                edge("1/0", "1/1", 1, 0, false, false),
                edge("8/0", "9/0", 6, 0, false, false),
                // A scale-cut piece's label.
                edge("9/1.0", "10/0", 15, 4, false, true),
                // Fitted, and none of the 13 agreed.
                none_agree,
            ],
            ..Default::default()
        };
        let w = suspect_windows(&report, &[]);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![5, 6, 9, 10, 17, 18]);
        assert_eq!(w[&5].edges, vec!["5/0 – 6/0: 3 of 15 shared frames agree (refused)".to_string()]);
        assert!(w[&5].pieces.is_empty());
        // With reprojection errors only the side that fits its observations worse is named
        // (median 0.28 px: 10/0 at 1.07×).
        let errors = [err("5/0", 60, 0.317), err("6/0", 60, 0.257), err("9/1.0", 30, 0.26), err("10/0", 30, 0.30)];
        let w = suspect_windows(&report, &errors);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![5, 10, 17, 18]);
        // A refused edge whose worse side fits its observations about as well as the median
        // piece names nothing (the 1,920-frame bench's window 12, seed 12: 1.001×).
        let errors = [err("5/0", 60, 0.317), err("6/0", 60, 0.257), err("9/1.0", 30, 0.27), err("10/0", 30, 0.28)];
        let w = suspect_windows(&report, &errors);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![5, 17, 18], "{w:?}");
        // Joined, but with 11 of 20 frames (two sub-models of window 12): suspect. 14 of 15
        // and 10 of 12 are not.
        let report = MergeReport {
            edges: vec![
                edge("12/0", "12/1", 20, 11, true, true),
                edge("7/1", "8/0", 15, 14, true, true),
                edge("5/1", "6/1", 12, 10, true, true),
            ],
            ..Default::default()
        };
        let w = suspect_windows(&report, &[]);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![12]);
        assert_eq!(w[&12].edges, vec!["12/0 – 12/1: 11 of 20 shared frames agree (joined)".to_string()]);
    }

    #[test]
    fn a_joined_edge_names_its_piece_only_when_that_piece_fits_worse_than_the_median() {
        // The 1,920-frame bench's two joined edges between straight pieces (seed 12), and one
        // refused edge: refused needs no support from the error.
        let report = MergeReport {
            edges: vec![
                edge("5/1", "6/1", 12, 6, true, true),
                edge("17/1", "18/1", 13, 9, true, true),
                edge("11/0", "12/0", 15, 1, false, true),
            ],
            ..Default::default()
        };
        let mut errors: Vec<PieceError> = (20..40).map(|w| err(&format!("{w}/0"), 40, 0.26)).collect();
        errors.extend([err("5/1", 20, 0.260), err("6/1", 12, 0.258), err("17/1", 13, 0.283), err("18/1", 18, 0.277)]);
        errors.extend([err("11/0", 30, 0.25), err("12/0", 60, 0.30)]);
        let w = suspect_windows(&report, &errors);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![12], "{w:?}");
        // The same joined edge with the named piece at 1.2× the median names it.
        errors.push(err("18/1", 18, 0.312));
        errors.retain(|p| !(p.label == "18/1" && p.mean_reproj_error == Some(0.277)));
        let w = suspect_windows(&report, &errors);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![12, 18], "{w:?}");
        assert_eq!(w[&18].edges, vec!["17/1 – 18/1: 9 of 13 shared frames agree (joined)".to_string()]);
        // Without errors to judge by, a joined edge names both sides, as before.
        let w = suspect_windows(&report, &[]);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![5, 6, 11, 12, 17, 18]);
    }

    #[test]
    fn a_piece_fitting_its_observations_much_worse_than_the_median_names_its_window() {
        // Like the 1,920-frame bench's keyframe pieces: most at 0.25–0.30 px, bent ones (no
        // edge to show it) at 0.36 and 0.57 px.
        let mut errors: Vec<PieceError> =
            (0..20).map(|w| err(&format!("{w}/0"), 40, 0.25 + 0.0025 * w as f64)).collect();
        errors.push(err("3/1", 36, 0.568));
        errors.push(err("16/1", 44, 0.361));
        // Too few images to judge, however high.
        errors.push(err("7/2", 9, 0.9));
        let w = suspect_windows(&MergeReport::default(), &errors);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![3, 16]);
        assert!(w[&3].edges.is_empty());
        assert_eq!(w[&3].pieces.len(), 1);
        assert!(w[&3].pieces[0].starts_with("3/1: mean reprojection error 0.568 px over 36 images"), "{:?}", w[&3]);
        // The largest healthy piece, 0.2975 px, is 1.08× the median (0.275 px): not named; nor
        // one at 1.2×.
        assert!(!w.contains_key(&19));
        errors.push(err("11/1", 31, 0.33));
        assert!(!suspect_windows(&MergeReport::default(), &errors).contains_key(&11));
    }
}
