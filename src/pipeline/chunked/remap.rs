//! Keyframe windows mapped again over every frame where their pieces disagree with another
//! piece. With a keyframe stride (`--chunk-stride 2`, `long`) a window's mapper sees every
//! second frame, and where the camera turns or pauses that can leave its model bent: on the
//! 960-frame bench database window 5 (frames 447–566, 60 keyframes) came out in one sub-model
//! with every keyframe registered, yet 100–280 mm from the truth in its first and middle
//! stretches and 380–870 mm over its last 20 frames (after a similarity of the whole window);
//! mapped over all 120 of its frames it was within 33 mm everywhere (78 s instead of 12 s).
//! The merge shows such a window: its piece shares enough frames with the next window's piece
//! but few of them agree with one similarity ("3 of 15 shared frames agree"), and the merged
//! model that kept the bent piece was 183 mm RMS from the truth where every other model of
//! the clip was within 20 mm.
//!
//! So after a first merge, each window named by an edge that carried fewer than
//! [`MIN_AGREEING_SHARE`] of its shared frames (refused or joined; both sides: which of the
//! two is bent is not known) is mapped again over every frame of its stretch, into
//! `WS/chunks/NNN-every-frame/` (resumable like any window), and that run replaces the
//! keyframe run when its largest sub-model holds at least as many of the window's keyframes;
//! then the pieces are merged again. Edges refused for too few shared frames, or for shared
//! frames too close together to fix a scale, are not a disagreement and do not count.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::merge::MergeReport;
use super::stage::{ChunkedStage, WindowReport};
use crate::colmap::model::Reconstruction;
use crate::pipeline::reconstruct::ReconstructError;
use crate::process::Cancel;

/// One keyframe window mapped again over every frame (`report.json`'s `chunked.every_frame`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EveryFrameRemap {
    pub window: usize,
    /// The refused edges that named it (`a – b: reason`).
    pub edges: Vec<String>,
    /// The window's keyframes in the largest sub-model of its keyframe run, and of the
    /// every-frame run.
    pub keyframes_before: usize,
    pub keyframes_after: usize,
    /// The every-frame run replaced the keyframe run in the merge.
    pub kept: bool,
    /// The every-frame run's record (frames, registered, seconds, log).
    pub run: WindowReport,
}

/// The window of a piece label `window/sub`.
fn window_of(label: &str) -> Option<usize> {
    label.split('/').next()?.parse().ok()
}

/// Of the frames two pieces share, at least this share must agree with the edge's similarity
/// for neither to be suspected of a bend. On the bench databases the edges between healthy
/// pieces carried 83–100% of their shared frames; those into bent models 3 of 15 (refused),
/// 9 of 15 and 11 of 20 (accepted: at least half agreed).
pub const MIN_AGREEING_SHARE: f64 = 0.75;

/// Windows named by an edge that was fitted (it has a scale) and carried fewer than
/// [`MIN_AGREEING_SHARE`] of its shared frames, accepted or not, with those edges.
pub fn disagreeing_windows(report: &MergeReport) -> BTreeMap<usize, Vec<String>> {
    let mut out: BTreeMap<usize, Vec<String>> = BTreeMap::new();
    let disagrees = |e: &&super::merge::EdgeReport| {
        e.scale.is_some() && (e.inliers as f64) < MIN_AGREEING_SHARE * e.shared_frames as f64
    };
    for e in report.edges.iter().filter(disagrees) {
        let text = format!(
            "{} – {}: {} of {} shared frames agree ({})",
            e.a,
            e.b,
            e.inliers,
            e.shared_frames,
            if e.accepted { "joined" } else { "refused" }
        );
        for w in [window_of(&e.a), window_of(&e.b)].into_iter().flatten() {
            let list = out.entry(w).or_default();
            if !list.contains(&text) {
                list.push(text.clone());
            }
        }
    }
    out
}

/// Of `keyframes` (clip frame names), how many the largest of `subs` holds.
fn keyframes_in_largest(subs: &[(String, Reconstruction)], keyframes: &[String]) -> usize {
    let Some((_, m)) = subs.iter().max_by_key(|(_, m)| m.images.len()) else { return 0 };
    let names: std::collections::HashSet<&str> = m.images.values().map(|im| im.name.as_str()).collect();
    keyframes.iter().filter(|n| names.contains(n.as_str())).count()
}

/// Maps each of `suspects`' windows again over every frame and puts the kept runs in place of
/// their keyframe runs in `windows`.
pub async fn remap_every_frame(
    stage: &ChunkedStage,
    windows: &mut [WindowReport],
    suspects: &BTreeMap<usize, Vec<String>>,
    cancel: &Cancel,
) -> Result<Vec<EveryFrameRemap>, ReconstructError> {
    let all = stage.windows();
    let todo: Vec<_> = suspects.keys().filter_map(|&i| all.get(i)).map(|w| w.every_frame()).collect();
    if todo.is_empty() {
        return Ok(Vec::new());
    }
    tracing::warn!(
        "chunks: pieces of window(s) {} disagree with a neighbour's on their shared frames; mapping those windows again over every frame",
        suspects.keys().map(|i| i.to_string()).collect::<Vec<_>>().join(", ")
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
        let keyframes = stage.window_names(&all[i]);
        let before = keyframes_in_largest(&super::stage::read_window(stage, &windows[pos])?, &keyframes);
        let after = keyframes_in_largest(&super::stage::read_window(stage, &run)?, &keyframes);
        let kept = after >= before && after > 0;
        tracing::info!(
            "chunks: window {i} over every frame: {}/{} frames in {} sub-model(s), {after} of its {} keyframes in the largest (keyframe run {before}); {}",
            run.registered,
            run.frames,
            run.submodels,
            keyframes.len(),
            if kept { "kept" } else { "keyframe run kept" }
        );
        if kept {
            windows[pos] = run.clone();
        }
        out.push(EveryFrameRemap {
            window: i,
            edges: suspects.get(&i).cloned().unwrap_or_default(),
            keyframes_before: before,
            keyframes_after: after,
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

    #[test]
    fn fitted_edges_carrying_under_three_quarters_of_their_shared_frames_name_both_windows() {
        let report = MergeReport {
            edges: vec![
                edge("4/0", "5/0", 15, 15, true, true),
                // Fitted, refused: 3 of 15 agree. Both windows are named.
                edge("5/0", "6/0", 15, 3, false, true),
                // Too few shared frames, or too close together: no fit, no disagreement.
                edge("1/0", "1/1", 1, 0, false, false),
                edge("8/0", "9/0", 6, 0, false, false),
                // A scale-cut piece's label.
                edge("9/1.0", "10/0", 15, 4, false, true),
            ],
            ..Default::default()
        };
        let w = disagreeing_windows(&report);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![5, 6, 9, 10]);
        assert_eq!(w[&5], vec!["5/0 – 6/0: 3 of 15 shared frames agree (refused)".to_string()]);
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
        let w = disagreeing_windows(&report);
        assert_eq!(w.keys().copied().collect::<Vec<_>>(), vec![12]);
        assert_eq!(w[&12], vec!["12/0 – 12/1: 11 of 20 shared frames agree (joined)".to_string()]);
    }
}
