//! Cutting the frame order into overlapping windows, and the chunking options.

pub use super::heuristics::{MAX_STRIDE, MIN_KEYFRAME_INLIERS, WINDOW_INIT_MIN_TRI_ANGLE_DEG};
use serde::{Deserialize, Serialize};

/// How a clip is cut and merged (`--chunk-frames`, `--chunk-overlap`, `--parallel-chunks`, or
/// a profile's `[chunking]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkOptions {
    /// Frames each window maps (keyframes, with a stride above 1).
    pub frames: usize,
    /// Frames each window shares with the next (keyframes, with a stride above 1).
    pub overlap: usize,
    /// Windows map every `stride`-th frame of the clip (frames 0, S, 2S, …: the keyframes); the
    /// others are registered into the merged models afterwards with the leftovers
    /// ([`super::leftovers`]), by PnP against points the keyframes triangulated. 1: every frame.
    #[serde(default = "one")]
    pub stride: usize,
    /// Windows mapped at the same time (threads are split between them).
    pub parallel: usize,
    /// Pieces are joined only where they share at least this many registered frames.
    pub min_shared: usize,
    /// Refine each merged model with `colmap bundle_adjuster`.
    pub final_ba: bool,
    /// Map every window after the first with the first window's camera, fixed (see
    /// `stage::SharedCamera`); off, each window refines its own intrinsics.
    #[serde(default = "yes")]
    pub shared_camera: bool,
    /// Register the frames no window placed into the nearest merged model before its final
    /// adjustment (`super::leftovers`).
    #[serde(default = "yes")]
    pub register_leftovers: bool,
}

fn yes() -> bool {
    true
}

fn one() -> usize {
    1
}

impl Default for ChunkOptions {
    fn default() -> Self {
        Self {
            frames: 120,
            overlap: 30,
            stride: 1,
            parallel: 2,
            min_shared: 5,
            final_ba: true,
            shared_camera: true,
            register_leftovers: true,
        }
    }
}

impl ChunkOptions {
    /// Checks the numbers against each other (the CLI and profiles come through here).
    pub fn validate(&self) -> Result<(), String> {
        if self.frames < 10 {
            return Err(format!("--chunk-frames {} is too small: a window needs at least 10 frames", self.frames));
        }
        if self.overlap > self.frames / 2 || self.overlap == 0 {
            return Err(format!(
                "--chunk-overlap {} must be at least 1 and at most half of --chunk-frames {}",
                self.overlap, self.frames
            ));
        }
        if self.min_shared < 3 || self.min_shared > self.overlap {
            return Err(format!(
                "chunking: min_shared {} must be at least 3 and at most the overlap {}",
                self.min_shared, self.overlap
            ));
        }
        if self.stride == 0 || self.stride > MAX_STRIDE {
            return Err(format!("--chunk-stride {} must be between 1 and {MAX_STRIDE}", self.stride));
        }
        if self.stride > 1 && !self.register_leftovers {
            return Err(format!(
                "--chunk-stride {} leaves every frame between keyframes to the leftover registration, which --no-register-leftovers turns off",
                self.stride
            ));
        }
        if self.parallel == 0 {
            return Err("--parallel-chunks must be at least 1".into());
        }
        Ok(())
    }
}

/// One window: the clip frames it maps (`frames`, keyframes of `start..end` in clip order).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    pub index: usize,
    pub start: usize,
    pub end: usize,
    /// The clip frames mapped, ascending (every frame of `start..end` without a stride).
    pub frames: Vec<usize>,
    /// A keyframe window mapped again over every frame of `start..end` ([`Window::every_frame`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub every_frame: bool,
    /// A keyframe window mapped again over its keyframes each moved one frame on
    /// ([`Window::other_keyframes`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub other_keyframes: bool,
}

impl Window {
    /// The same stretch of the clip with every frame in it (`super::remap`).
    pub fn every_frame(&self) -> Window {
        Window { frames: (self.start..self.end).collect(), every_frame: true, other_keyframes: false, ..self.clone() }
    }

    /// The same stretch of the clip over its keyframes each moved one frame on (the last
    /// frame of the stretch at most; a frame reached twice counted once), so the gaps stay the
    /// keyframes' (`super::remap`): with a stride of 2, the frames the keyframe run skipped.
    pub fn other_keyframes(&self) -> Window {
        let last = self.end.saturating_sub(1);
        let mut frames: Vec<usize> = self.frames.iter().map(|&f| (f + 1).min(last)).collect();
        frames.dedup();
        Window { frames, every_frame: false, other_keyframes: true, ..self.clone() }
    }

    /// Frames the window maps.
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

/// The frames windows map with a keyframe `stride`: frame 0, then from each keyframe `k` the
/// furthest frame `k + d` (`d ≤ stride`) sharing at least `min_inliers` verified matches with
/// it (`inliers(k, k + d)`), or `k + 1` when none does. Where the camera moves fast (a quick
/// head turn) frames two apart can share too little for a mapper to carry its model from one
/// to the next: seen on the 1,920-frame bench clip, frames 166 and 168 shared 27 inliers and
/// 164 and 168 none, and a window of every second frame broke there into a model it could not
/// restart. Every frame there stays a keyframe. With `stride` 1, every frame.
pub fn keyframes(n: usize, stride: usize, min_inliers: usize, inliers: impl Fn(usize, usize) -> usize) -> Vec<usize> {
    let mut out = Vec::with_capacity(n.div_ceil(stride.max(1)));
    let mut k = 0;
    while k < n {
        out.push(k);
        let last = (k + stride.max(1)).min(n - 1);
        k = (k + 2..=last).rev().find(|&j| inliers(k, j) >= min_inliers).unwrap_or(k + 1);
    }
    out
}

/// Windows of `frames` of the `mapped` frames (ascending clip frames, e.g. [`keyframes`]), each
/// starting `frames - overlap` mapped frames after the one before; a last window shorter than
/// half a window is folded into the one before it (a short window maps badly and adds a merge
/// for little). A clip no longer than one window is one window. The last window runs to the
/// clip's end `n`; frames between mapped frames are left to the leftover registration.
pub fn windows(mapped: &[usize], n: usize, frames: usize, overlap: usize) -> Vec<Window> {
    let m = mapped.len();
    let step = frames.saturating_sub(overlap).max(1);
    let mut cut: Vec<(usize, usize)> = Vec::new();
    let mut start = 0;
    while start < m {
        let end = (start + frames).min(m);
        cut.push((start, end));
        if end == m {
            break;
        }
        start += step;
    }
    if cut.len() >= 2 {
        let (s, e) = cut[cut.len() - 1];
        if e - s < frames / 2 || e - cut[cut.len() - 2].1 < frames / 4 {
            cut.pop();
            let k = cut.len() - 1;
            cut[k].1 = m;
        }
    }
    cut.into_iter()
        .enumerate()
        .map(|(index, (s, e))| Window {
            index,
            start: mapped[s],
            end: if e == m { n } else { mapped[e] },
            frames: mapped[s..e].to_vec(),
            every_frame: false,
            other_keyframes: false,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_the_clip_with_the_overlap() {
        let all: Vec<usize> = (0..400).collect();
        let w = windows(&all[..240], 240, 80, 20);
        assert_eq!(
            w.iter().map(|w| (w.start, w.end)).collect::<Vec<_>>(),
            vec![(0, 80), (60, 140), (120, 200), (180, 240)]
        );
        for p in w.windows(2) {
            assert_eq!(p[0].end - p[1].start, 20);
        }
        // A short tail joins the last window.
        let w = windows(&all[..250], 250, 80, 20);
        assert_eq!(w.last().map(|w| (w.start, w.end)), Some((180, 250)));
        assert_eq!(
            windows(&all[..50], 50, 80, 20),
            vec![Window {
                index: 0,
                start: 0,
                end: 50,
                frames: all[..50].to_vec(),
                every_frame: false,
                other_keyframes: false
            }]
        );
        assert!(windows(&[], 0, 80, 20).is_empty());
        for n in 1..400 {
            let w = windows(&all[..n], n, 60, 15);
            assert_eq!(w[0].start, 0);
            assert_eq!(w.last().unwrap().end, n);
            assert!(w.windows(2).all(|p| p[0].end > p[1].start), "n={n}: {w:?}");
            assert!(w.iter().enumerate().all(|(i, x)| x.index == i && !x.is_empty()));
        }
    }

    /// Keyframes of a clip whose every pair of frames up to `stride` apart shares plenty.
    fn uniform(n: usize, stride: usize) -> Vec<usize> {
        keyframes(n, stride, MIN_KEYFRAME_INLIERS, |_, _| 500)
    }

    #[test]
    fn with_a_stride_windows_count_keyframes_and_share_them() {
        assert_eq!(uniform(9, 2), vec![0, 2, 4, 6, 8]);
        assert_eq!(uniform(10, 2), vec![0, 2, 4, 6, 8, 9]);
        assert_eq!(uniform(5, 1), vec![0, 1, 2, 3, 4]);
        assert_eq!(uniform(1, 3), vec![0]);
        assert!(uniform(0, 2).is_empty());
        // 480 frames, every second one: 240 keyframes in windows of 80 sharing 20.
        let w = windows(&uniform(480, 2), 480, 80, 20);
        assert_eq!(
            w.iter().map(|w| (w.start, w.end)).collect::<Vec<_>>(),
            vec![(0, 160), (120, 280), (240, 400), (360, 480)]
        );
        // (frame 479 is the last keyframe: 478 and 479 are one apart.)
        for x in &w[..3] {
            assert_eq!(x.len(), 80);
            assert!(x.frames.iter().all(|f| f % 2 == 0));
        }
        for p in w.windows(2) {
            let shared = p[0].frames.iter().filter(|f| p[1].frames.contains(f)).count();
            assert_eq!(shared, 20);
        }
        for n in 1..300 {
            for s in 1..=4 {
                let k = uniform(n, s);
                let w = windows(&k, n, 40, 10);
                assert_eq!(w.last().unwrap().end, n, "n={n} s={s}");
                // Every keyframe is in some window, and nothing else is.
                let mut seen: Vec<usize> = w.iter().flat_map(|x| x.frames.clone()).collect();
                seen.sort();
                seen.dedup();
                assert_eq!(seen, k, "n={n} s={s}");
                assert!(k.windows(2).all(|p| p[1] - p[0] <= s), "n={n} s={s}: {k:?}");
                assert_eq!(k.last(), Some(&(n - 1)), "the last frame is a keyframe");
            }
        }
    }

    #[test]
    fn where_frames_two_apart_share_little_every_frame_is_a_keyframe() {
        // Frames 6..9 move fast: frames 6 and 7 share 40 inliers with the one two ahead, frames
        // elsewhere 300; neighbours always share 300.
        let inliers = |a: usize, b: usize| if b - a == 1 || !(6..8).contains(&a) { 300 } else { 40 };
        assert_eq!(keyframes(16, 2, MIN_KEYFRAME_INLIERS, inliers), vec![0, 2, 4, 6, 7, 8, 10, 12, 14, 15]);
        // A stride of 3 takes the furthest frame that shares enough.
        let inliers = |a: usize, b: usize| if b - a == 3 { 50 } else { 300 };
        assert_eq!(keyframes(9, 3, MIN_KEYFRAME_INLIERS, inliers), vec![0, 2, 4, 6, 8]);
    }

    #[test]
    fn other_keyframes_move_each_keyframe_one_frame_on_within_the_stretch() {
        let w = Window {
            index: 3,
            start: 100,
            end: 112,
            frames: vec![100, 102, 104, 105, 106, 108, 110, 111],
            every_frame: false,
            other_keyframes: false,
        };
        let o = w.other_keyframes();
        // 111 + 1 is past the stretch: 111 again, counted once.
        assert_eq!(o.frames, vec![101, 103, 105, 106, 107, 109, 111]);
        assert!(o.other_keyframes && !o.every_frame);
        assert_eq!((o.index, o.start, o.end), (3, 100, 112));
        // No frame outside the stretch, and the gaps are the keyframes' (at most the stride).
        assert!(o.frames.windows(2).all(|p| p[1] > p[0] && p[1] - p[0] <= 2));
        let e = o.every_frame();
        assert!(e.every_frame && !e.other_keyframes);
        assert_eq!(e.frames, (100..112).collect::<Vec<_>>());
    }

    #[test]
    fn options_are_checked_against_each_other() {
        let ok = ChunkOptions { frames: 80, overlap: 20, ..Default::default() };
        assert!(ok.validate().is_ok());
        for (bad, needle) in [
            (ChunkOptions { frames: 5, ..ok.clone() }, "too small"),
            (ChunkOptions { overlap: 60, ..ok.clone() }, "at most half"),
            (ChunkOptions { overlap: 0, ..ok.clone() }, "at least 1"),
            (ChunkOptions { min_shared: 30, ..ok.clone() }, "min_shared"),
            (ChunkOptions { parallel: 0, ..ok.clone() }, "--parallel-chunks"),
            (ChunkOptions { stride: 0, ..ok.clone() }, "--chunk-stride 0"),
            (ChunkOptions { stride: 9, ..ok.clone() }, "between 1 and 8"),
            (ChunkOptions { stride: 2, register_leftovers: false, ..ok.clone() }, "--no-register-leftovers"),
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
    }
}
