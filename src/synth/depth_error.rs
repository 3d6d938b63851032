//! The errors of a monocular depth network (`--depth-error X`), laid over the true depth: the
//! method reads predicted depth (DPT in Ego4D's baseline), not true depth, so the VQ3D
//! localizer must be tested with depth that is wrong the way predicted depth is:
//! - a scale bias per frame (the network's scale drifts from frame to frame): a factor
//!   exp(N(0, 0.06·X)), i.e. about ±6% at X = 1;
//! - relative noise, smooth in the image (value noise on a 12-pixel lattice): ±3% at X = 1;
//! - blurred depth edges (the network's output is smooth across object boundaries): a box
//!   filter of radius round(2·X) pixels before the other two.
//!
//! X = 0 leaves the depth exact. Everything is a pure function of the seed and the frame.

use super::rng::{Rng, hash3};

/// Relative noise amplitude and scale-bias spread at X = 1.
const NOISE_AT_1: f32 = 0.03;
const SCALE_SIGMA_AT_1: f64 = 0.06;
const LATTICE_PX: f32 = 12.0;

/// The per-frame scale factor of frame `f` (1 for X = 0).
pub fn frame_scale(seed: u64, f: usize, strength: f64) -> f64 {
    if strength <= 0.0 {
        return 1.0;
    }
    let mut rng = Rng::stream(seed, &format!("depth-scale-{f}"));
    (SCALE_SIGMA_AT_1 * strength * rng.normal()).exp()
}

/// Separable box blur of radius `r` (edges clamped).
fn box_blur(v: &mut [f32], w: usize, h: usize, r: usize) {
    if r == 0 {
        return;
    }
    let mut tmp = vec![0.0f32; v.len()];
    for y in 0..h {
        let row = &v[y * w..(y + 1) * w];
        for x in 0..w {
            let (a, b) = (x.saturating_sub(r), (x + r).min(w - 1));
            tmp[y * w + x] = row[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    }
    for x in 0..w {
        for y in 0..h {
            let (a, b) = (y.saturating_sub(r), (y + r).min(h - 1));
            v[y * w + x] = (a..=b).map(|yy| tmp[yy * w + x]).sum::<f32>() / (b - a + 1) as f32;
        }
    }
}

/// Smooth value noise in [-1, 1] at pixel (x, y).
fn value_noise(seed: u32, f: u32, x: usize, y: usize) -> f32 {
    let (u, v) = (x as f32 / LATTICE_PX, y as f32 / LATTICE_PX);
    let (i, j) = (u.floor() as i32, v.floor() as i32);
    let (a, b) = (u - i as f32, v - j as f32);
    let (a, b) = (a * a * (3.0 - 2.0 * a), b * b * (3.0 - 2.0 * b));
    let g = |di: i32, dj: i32| hash3(seed, i + di, j + dj, f) * 2.0 - 1.0;
    (g(0, 0) * (1.0 - a) + g(1, 0) * a) * (1.0 - b) + (g(0, 1) * (1.0 - a) + g(1, 1) * a) * b
}

/// Turns the true z-depth of frame `f` (metres, row-major `w × h`) into a predicted one.
/// Returns the frame's scale factor.
pub fn apply(depth: &mut [f32], w: usize, h: usize, seed: u64, f: usize, strength: f64) -> f64 {
    if strength <= 0.0 {
        return 1.0;
    }
    box_blur(depth, w, h, (2.0 * strength).round() as usize);
    let scale = frame_scale(seed, f, strength);
    let amp = NOISE_AT_1 * strength as f32;
    let s32 = (seed as u32) ^ 0x5DEE_CE66;
    for y in 0..h {
        for x in 0..w {
            let d = &mut depth[y * w + x];
            *d *= scale as f32 * (1.0 + amp * value_noise(s32, f as u32, x, y));
        }
    }
    scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strength_zero_is_exact_and_errors_grow_with_strength() {
        let (w, h) = (64, 48);
        // A step edge: near box on the left half, far wall on the right.
        let truth: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { 1.0 } else { 4.0 }).collect();
        let mut d0 = truth.clone();
        assert_eq!(apply(&mut d0, w, h, 7, 3, 0.0), 1.0);
        assert_eq!(d0, truth);
        let rel_err = |s: f64| {
            let mut d = truth.clone();
            let scale = apply(&mut d, w, h, 7, 3, s);
            // Away from the edge, after removing the frame's scale: the relative noise only.
            let mut worst = 0.0f32;
            for y in 0..h {
                for x in (0..8).chain(w - 8..w) {
                    let i = y * w + x;
                    worst = worst.max((d[i] / (scale as f32 * truth[i]) - 1.0).abs());
                }
            }
            // At the edge: blurred, strictly between the two depths.
            let edge = d[(h / 2) * w + w / 2] / scale as f32;
            (worst, edge, scale)
        };
        let (w1, e1, s1) = rel_err(1.0);
        let (w2, _, s2) = rel_err(2.0);
        assert!(w1 > 0.0 && w1 <= NOISE_AT_1 + 1e-6, "noise {w1}");
        assert!(w2 > w1, "noise does not grow: {w1} vs {w2}");
        assert!(e1 > 1.2 && e1 < 3.8, "edge not blurred: {e1}");
        assert!(s1 != 1.0 && ((s2.ln() / s1.ln()) - 2.0).abs() < 1e-9, "scale bias {s1} {s2}");
        // Deterministic per frame, different between frames.
        assert_eq!(frame_scale(7, 3, 1.0), s1);
        assert_ne!(frame_scale(7, 4, 1.0), s1);
    }
}
