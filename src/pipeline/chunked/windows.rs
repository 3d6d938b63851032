//! Cutting the frame order into overlapping windows, and the chunking options.

use serde::{Deserialize, Serialize};

/// How a clip is cut and merged (`--chunk-frames`, `--chunk-overlap`, `--parallel-chunks`, or
/// a profile's `[chunking]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChunkOptions {
    /// Frames per window.
    pub frames: usize,
    /// Frames each window shares with the next.
    pub overlap: usize,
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

impl Default for ChunkOptions {
    fn default() -> Self {
        Self {
            frames: 120,
            overlap: 30,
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
        if self.parallel == 0 {
            return Err("--parallel-chunks must be at least 1".into());
        }
        Ok(())
    }
}

/// One window: frames `start..end` of the clip's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    pub index: usize,
    pub start: usize,
    pub end: usize,
}

impl Window {
    pub fn len(&self) -> usize {
        self.end - self.start
    }
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// Windows of `frames` frames, each starting `frames - overlap` after the one before; a last
/// window shorter than half a window is folded into the one before it (a short window maps
/// badly and adds a merge for little). A clip no longer than one window is one window.
pub fn windows(n: usize, frames: usize, overlap: usize) -> Vec<Window> {
    let step = frames.saturating_sub(overlap).max(1);
    let mut out = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start + frames).min(n);
        out.push(Window { index: out.len(), start, end });
        if end == n {
            break;
        }
        start += step;
    }
    if out.len() >= 2 {
        let last = out[out.len() - 1];
        if last.len() < frames / 2 || last.end - out[out.len() - 2].end < frames / 4 {
            out.pop();
            let k = out.len() - 1;
            out[k].end = n;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_the_clip_with_the_overlap() {
        let w = windows(240, 80, 20);
        assert_eq!(
            w.iter().map(|w| (w.start, w.end)).collect::<Vec<_>>(),
            vec![(0, 80), (60, 140), (120, 200), (180, 240)]
        );
        for p in w.windows(2) {
            assert_eq!(p[0].end - p[1].start, 20);
        }
        // A short tail joins the last window.
        let w = windows(250, 80, 20);
        assert_eq!(w.last().map(|w| (w.start, w.end)), Some((180, 250)));
        assert_eq!(windows(50, 80, 20), vec![Window { index: 0, start: 0, end: 50 }]);
        assert!(windows(0, 80, 20).is_empty());
        for n in 1..400 {
            let w = windows(n, 60, 15);
            assert_eq!(w[0].start, 0);
            assert_eq!(w.last().unwrap().end, n);
            assert!(w.windows(2).all(|p| p[0].end > p[1].start), "n={n}: {w:?}");
            assert!(w.iter().enumerate().all(|(i, x)| x.index == i && !x.is_empty()));
        }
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
        ] {
            let e = bad.validate().unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
    }
}
