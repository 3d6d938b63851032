//! Segments that make COLMAP fail the way real egocentric clips do (`--preset hard`): glances
//! at a bare surface inside a walk, a near-camera occluder (a hand, an arm) crossing the view,
//! and exposure jumps (auto-exposure catching up after a change of light). Fast head turns are
//! in the camera path (`path.rs`), motion blur in the renderer. Each kind of event has its own
//! random stream, so a clip without them is byte-identical to one made before they existed.

use serde::Serialize;

use super::render::FrameImage;
use super::rng::Rng;

/// A near-camera occluder in one frame: an ellipse in pixels, at `depth_m` metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Occluder {
    pub cx: f64,
    pub cy: f64,
    pub rx: f64,
    pub ry: f64,
    pub depth_m: f32,
    /// Skin-like base colour (linear 0..1).
    pub colour: [f32; 3],
}

/// Per-frame hazards of a clip.
pub struct Hazards {
    /// Frames that see only a bare surface although the camera walks on.
    pub bare: Vec<bool>,
    pub occluder: Vec<Option<Occluder>>,
    /// Gain factor of the exposure jumps (1 elsewhere).
    pub gain: Vec<f32>,
}

/// Event counts per 100 frames (each may be fractional: the remainder is a chance).
#[derive(Clone, Copy, Debug, Default)]
pub struct HazardRates {
    pub bare_glances: f64,
    pub occluders: f64,
    pub exposure_jumps: f64,
}

fn count(rng: &mut Rng, per100: f64, frames: usize) -> usize {
    let x = per100 * frames as f64 / 100.0;
    x.floor() as usize + usize::from(rng.chance(x.fract()))
}

/// Starts of `k` events of `len` frames inside runs of `walk` frames, not overlapping each
/// other (with a gap of `gap` frames).
fn starts(
    rng: &mut Rng,
    walk: &[bool],
    k: usize,
    len: usize,
    gap: usize,
    taken: &mut Vec<(usize, usize)>,
) -> Vec<usize> {
    let n = walk.len();
    let mut out = Vec::new();
    for _ in 0..k {
        for _ in 0..50 {
            if n <= len + 2 {
                break;
            }
            let s = 1 + rng.below(n - len - 1);
            let inside = (s..s + len).all(|f| walk[f]);
            let free = taken.iter().all(|&(a, b)| s + len + gap <= a || s >= b + gap);
            if inside && free {
                taken.push((s, s + len));
                out.push(s);
                break;
            }
        }
    }
    out
}

/// Plans the hazards of a clip of `walk.len()` frames; `walk[f]` is false inside breaks.
pub fn plan(seed: u64, walk: &[bool], rates: &HazardRates, width: usize, height: usize) -> Hazards {
    let n = walk.len();
    let mut bare = vec![false; n];
    let mut occluder = vec![None; n];
    let mut gain = vec![1.0f32; n];
    let mut taken: Vec<(usize, usize)> = Vec::new();

    // Bare glances: 2-4 frames of a featureless surface (a wall from close by, the sky in a
    // window), too short to split a sequentially matched model on their own.
    let mut rng = Rng::stream(seed, "bare-glances");
    let k = count(&mut rng, rates.bare_glances, n);
    for _ in 0..k {
        let len = 2 + rng.below(3);
        for s in starts(&mut rng, walk, 1, len, 3, &mut taken) {
            bare[s..s + len].fill(true);
        }
    }

    // Occluders: an ellipse a third of the image wide enters from one side at the bottom and
    // leaves by the other over 4-8 frames.
    let mut rng = Rng::stream(seed, "occluders");
    let k = count(&mut rng, rates.occluders, n);
    let (w, h) = (width as f64, height as f64);
    for _ in 0..k {
        let len = 4 + rng.below(5);
        let left = rng.chance(0.5);
        let (rx, ry) = (rng.range(0.25, 0.4) * w, rng.range(0.3, 0.5) * h);
        let (y0, y1) = (rng.range(0.55, 0.9) * h, rng.range(0.45, 0.9) * h);
        let depth_m = rng.range(0.25, 0.45) as f32;
        let tint = rng.range(-0.08, 0.08) as f32;
        let colour = [0.78 + tint, 0.58 + tint, 0.48 + tint];
        for s in starts(&mut rng, walk, 1, len, 2, &mut taken) {
            for (i, o) in occluder[s..s + len].iter_mut().enumerate() {
                let a = (i as f64 + 0.5) / len as f64;
                let x = -rx + a * (w + 2.0 * rx);
                let cx = if left { x } else { w - x };
                *o = Some(Occluder { cx, cy: y0 + a * (y1 - y0), rx, ry, depth_m, colour });
            }
        }
    }

    // Exposure jumps: the gain steps to 0.45-0.65 or 1.5-1.9 and relaxes back over a few
    // frames (clipped highlights, crushed shadows: fewer and different SIFT features).
    let mut rng = Rng::stream(seed, "exposure-jumps");
    let k = count(&mut rng, rates.exposure_jumps, n);
    for _ in 0..k {
        let s = rng.below(n.max(1));
        let g0 = if rng.chance(0.5) { rng.range(0.45, 0.65) } else { rng.range(1.5, 1.9) };
        let tau = rng.range(1.5, 3.0);
        for (f, g) in gain.iter_mut().enumerate().skip(s) {
            let d = (f - s) as f64;
            if d > 6.0 * tau {
                break;
            }
            *g *= (1.0 + (g0 - 1.0) * (-d / tau).exp()) as f32;
        }
    }
    Hazards { bare, occluder, gain }
}

/// Paints an occluder over a rendered frame: a smoothly shaded, nearly textureless skin-tone
/// ellipse at its depth; object ids there become 0 (the objects behind are hidden).
pub fn draw_occluder(img: &mut FrameImage, o: &Occluder, width: usize, height: usize, gain: f32) {
    for y in 0..height {
        let dy = (y as f64 + 0.5 - o.cy) / o.ry;
        if dy.abs() >= 1.0 {
            continue;
        }
        for x in 0..width {
            let dx = (x as f64 + 0.5 - o.cx) / o.rx;
            let r2 = dx * dx + dy * dy;
            if r2 >= 1.0 {
                continue;
            }
            let i = y * width + x;
            // A rounded, softly lit surface: brighter towards the upper left.
            let shade = (0.75 + 0.25 * (1.0 - r2).sqrt() - 0.08 * dx - 0.08 * dy) as f32;
            for c in 0..3 {
                img.rgb[i * 3 + c] = ((o.colour[c] * shade * gain).clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
            }
            img.depth[i] = o.depth_m;
            img.ids[i] = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_rates_means_no_hazards_and_events_stay_out_of_breaks() {
        let walk: Vec<bool> = (0..200).map(|f| !(90..100).contains(&f)).collect();
        let none = plan(3, &walk, &HazardRates::default(), 320, 240);
        assert!(none.bare.iter().all(|b| !b) && none.occluder.iter().all(Option::is_none));
        assert!(none.gain.iter().all(|&g| g == 1.0));
        let rates = HazardRates { bare_glances: 3.0, occluders: 3.0, exposure_jumps: 3.0 };
        let h = plan(3, &walk, &rates, 320, 240);
        let bare = h.bare.iter().filter(|b| **b).count();
        let occ = h.occluder.iter().filter(|o| o.is_some()).count();
        assert!(bare >= 2 * 3, "{bare} bare frames");
        assert!(occ >= 4 * 3, "{occ} occluded frames");
        assert!(h.gain.iter().any(|&g| (g - 1.0).abs() > 0.3));
        for f in 90..100 {
            assert!(!h.bare[f] && h.occluder[f].is_none(), "hazard inside the break at {f}");
        }
        assert!((0..200).all(|f| !(h.bare[f] && h.occluder[f].is_some())));
    }
}
