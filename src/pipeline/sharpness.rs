//! Steps 1 and 2 of [`crate::pipeline::intrinsics`]: each frame's sharpness (the variance of
//! its Laplacian, as OpenCV computes it) and the windows of consecutive sharp frames COLMAP
//! then calibrates on. Pure functions over images, kept apart from the COLMAP runs.

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::intrinsics::IntrinsicsError;
use crate::geometry::robust::median_in_place;

// ---------------------------------------------------------------------------------------------
// Sharpness

/// OpenCV's RGB → 8-bit grey (`cv2.cvtColor(…, COLOR_RGB2GRAY)`, fixed point).
fn gray_u8(img: &image::RgbImage) -> Vec<u8> {
    img.pixels().map(|p| ((p[0] as u32 * 4899 + p[1] as u32 * 9617 + p[2] as u32 * 1868 + 8192) >> 14) as u8).collect()
}

/// Variance of the Laplacian of a grey image (`cv2.Laplacian(gray, cv2.CV_64F).var()`).
pub fn laplacian_variance_gray(gray: &[u8], width: usize, height: usize) -> f64 {
    if width == 0 || height == 0 {
        return 0.0;
    }
    // Reflect-101 border: index −1 → 1, n → n − 2 (a single row/column reflects onto itself).
    let refl = |i: isize, n: usize| -> usize {
        if n == 1 {
            0
        } else if i < 0 {
            (-i) as usize
        } else if i as usize >= n {
            2 * (n - 1) - i as usize
        } else {
            i as usize
        }
    };
    let at = |x: isize, y: isize| gray[refl(y, height) * width + refl(x, width)] as f64;
    let (mut sum, mut sum2) = (0.0f64, 0.0f64);
    for y in 0..height as isize {
        for x in 0..width as isize {
            let l = at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1) - 4.0 * at(x, y);
            sum += l;
            sum2 += l * l;
        }
    }
    let n = (width * height) as f64;
    let mean = sum / n;
    (sum2 / n - mean * mean).max(0.0)
}

/// Variance of the Laplacian of an image file.
pub fn laplacian_variance(path: &Path) -> Result<f64, IntrinsicsError> {
    let img = image::open(path).map_err(|source| IntrinsicsError::Image { path: path.to_path_buf(), source })?;
    let rgb = img.to_rgb8();
    Ok(laplacian_variance_gray(&gray_u8(&rgb), rgb.width() as usize, rgb.height() as usize))
}

/// One frame's score.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameSharpness {
    pub file: String,
    pub laplacian_variance: f64,
    /// Median variance of the frames within `sharpness_radius` of this one.
    pub local_median: f64,
    pub sharp: bool,
}

/// Scores `files` (in `dir`) in parallel. A frame is sharp when its variance is above
/// `threshold` (absolute, Ego4D's 100) and at least `relative` × the median variance of the
/// frames within `radius` of it: the absolute number depends on resolution and scene texture
/// (at 320×240 a motion-blurred frame of a textured room still scores several hundred), the
/// ratio to its neighbours much less so. `relative = 0` is Ego4D's rule.
pub fn score_frames(
    dir: &Path,
    files: &[String],
    threshold: f64,
    relative: f64,
    radius: usize,
) -> Result<Vec<FrameSharpness>, IntrinsicsError> {
    let vars: Vec<f64> =
        files.par_iter().map(|f| laplacian_variance(&dir.join(f))).collect::<Result<Vec<_>, IntrinsicsError>>()?;
    Ok(classify(files, &vars, threshold, relative, radius))
}

/// The sharp/blurred decision of [`score_frames`] on given variances.
pub fn classify(files: &[String], vars: &[f64], threshold: f64, relative: f64, radius: usize) -> Vec<FrameSharpness> {
    (0..vars.len())
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(radius), (i + radius + 1).min(vars.len()));
            let local_median = median_in_place(&mut vars[lo..hi].to_vec()).unwrap_or(f64::NAN);
            let v = vars[i];
            FrameSharpness {
                file: files[i].clone(),
                laplacian_variance: v,
                local_median,
                sharp: v > threshold && v >= relative * local_median,
            }
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// Windows

/// A window: positions `first, first + step, …` (`len` frames) in the frame list.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    pub positions: Vec<usize>,
}

/// Cuts the runs of consecutive sharp frames into windows of `window` frames taking every
/// `step`-th frame of the run (a window spans `(window − 1)·step + 1` sharp frames); a run's
/// remainder becomes a window when it has at least `min_window` frames. Then keeps at most
/// `max_windows`, full windows first, evenly spread over the clip.
pub fn select_windows(
    sharp: &[bool],
    window: usize,
    min_window: usize,
    step: usize,
    max_windows: usize,
) -> Vec<Window> {
    let (window, step, min_window) = (window.max(1), step.max(1), min_window.max(1).min(window.max(1)));
    let mut all = Vec::new();
    let mut i = 0;
    while i < sharp.len() {
        if !sharp[i] {
            i += 1;
            continue;
        }
        let start = i;
        while i < sharp.len() && sharp[i] {
            i += 1;
        }
        let end = i; // run is start..end
        let span = (window - 1) * step + 1;
        let mut s = start;
        while s < end {
            let positions: Vec<usize> = (s..end.min(s + span)).step_by(step).collect();
            if positions.len() >= min_window {
                all.push(Window { positions });
            }
            s += span;
        }
    }
    if all.len() <= max_windows {
        return all;
    }
    // Prefer full windows; spread the choice evenly over the clip.
    let full: Vec<Window> = all.iter().filter(|w| w.positions.len() == window).cloned().collect();
    let pool = if full.len() >= max_windows { full } else { all };
    let n = pool.len();
    let mut picked: Vec<Window> = (0..max_windows).map(|k| pool[(k * n + n / 2) / max_windows].clone()).collect();
    picked.dedup();
    picked
}
