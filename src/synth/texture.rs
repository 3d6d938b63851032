//! Procedural surface textures: every surface of the scene gets its own image (no repeats, so
//! that SIFT matches are unambiguous), built from multi-scale value noise, stripes, planks or
//! tiles, and random shapes with sharp edges, in physical units (texels per metre), with a mip
//! pyramid so that distant surfaces do not alias.

use rayon::prelude::*;

use super::rng::{Rng, hash3};

/// What a surface looks like.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TexKind {
    Wall,
    Floor,
    Ceiling,
    Furniture,
    Object,
}

/// An RGB texture with its mip pyramid; `u`, `v` are metres on the surface.
pub struct Texture {
    /// Level 0 first; each level is (width, height, texels).
    levels: Vec<(usize, usize, Vec<[u8; 3]>)>,
    texels_per_m: f32,
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = (h.rem_euclid(1.0)) * 6.0;
    let i = h.floor() as i32;
    let f = h - i as f32;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    match i {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

#[inline]
fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// `x.floor()` as an integer, without the libm call (x86-64's baseline has no `roundss`);
/// equal to `x.floor() as i32` for every |x| < 2^31.
#[inline]
fn floor_i(x: f32) -> i32 {
    let i = x as i32;
    if (i as f32) > x { i - 1 } else { i }
}

/// The hashed corner values of one lattice cell, kept while consecutive texels of a row stay in
/// the same cell (the values are what [`hash3`] gives; only the recomputation is saved).
#[derive(Clone, Copy)]
struct Cell {
    xi: i32,
    yi: i32,
    h: [f32; 4],
}

impl Cell {
    const EMPTY: Cell = Cell { xi: i32::MIN, yi: i32::MIN, h: [0.0; 4] };
}

/// Value noise in [0, 1) at (x, y) lattice units; `cell` caches the last cell's corners.
#[inline]
fn value_noise(seed: u32, x: f32, y: f32, octave: u32, cell: &mut Cell) -> f32 {
    let (xi, yi) = (floor_i(x), floor_i(y));
    let (fx, fy) = (smooth(x - xi as f32), smooth(y - yi as f32));
    if cell.xi != xi || cell.yi != yi {
        *cell = Cell {
            xi,
            yi,
            h: [
                hash3(seed, xi, yi, octave),
                hash3(seed, xi + 1, yi, octave),
                hash3(seed, xi, yi + 1, octave),
                hash3(seed, xi + 1, yi + 1, octave),
            ],
        };
    }
    let [a, b, c, d] = cell.h;
    let ab = a + (b - a) * fx;
    let cd = c + (d - c) * fx;
    ab + (cd - ab) * fy
}

/// Parameters drawn once per surface.
struct Look {
    seed: u32,
    base: [f32; 3],
    alt: [f32; 3],
    /// Noise octaves: (scale in metres, amplitude).
    octaves: [(f32, f32); 4],
    pattern: Pattern,
}

enum Pattern {
    None,
    /// `cos`, `sin`: of the stripes' angle.
    Stripes {
        period: f32,
        cos: f32,
        sin: f32,
        duty: f32,
        contrast: f32,
    },
    Planks {
        width: f32,
        length: f32,
    },
    Tiles {
        size: f32,
        grout: f32,
    },
}

enum Shape {
    Disc { cx: f32, cy: f32, r: f32 },
    Ring { cx: f32, cy: f32, r: f32, w: f32 },
    Rect { cx: f32, cy: f32, hw: f32, hh: f32, c: f32, s: f32 },
    Tri { p: [(f32, f32); 3] },
}

impl Shape {
    fn bbox(&self) -> (f32, f32, f32, f32) {
        match *self {
            Shape::Disc { cx, cy, r } | Shape::Ring { cx, cy, r, .. } => (cx - r, cy - r, cx + r, cy + r),
            Shape::Rect { cx, cy, hw, hh, .. } => {
                let r = (hw * hw + hh * hh).sqrt();
                (cx - r, cy - r, cx + r, cy + r)
            }
            Shape::Tri { p } => {
                let xs = [p[0].0, p[1].0, p[2].0];
                let ys = [p[0].1, p[1].1, p[2].1];
                (
                    xs.iter().cloned().fold(f32::MAX, f32::min),
                    ys.iter().cloned().fold(f32::MAX, f32::min),
                    xs.iter().cloned().fold(f32::MIN, f32::max),
                    ys.iter().cloned().fold(f32::MIN, f32::max),
                )
            }
        }
    }

    fn contains(&self, x: f32, y: f32) -> bool {
        match *self {
            Shape::Disc { cx, cy, r } => (x - cx).powi(2) + (y - cy).powi(2) <= r * r,
            Shape::Ring { cx, cy, r, w } => {
                let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
                d <= r && d >= r - w
            }
            Shape::Rect { cx, cy, hw, hh, c, s } => {
                let (dx, dy) = (x - cx, y - cy);
                (dx * c + dy * s).abs() <= hw && (-dx * s + dy * c).abs() <= hh
            }
            Shape::Tri { p } => {
                let e = |a: (f32, f32), b: (f32, f32)| (b.0 - a.0) * (y - a.1) - (b.1 - a.1) * (x - a.0);
                let (d0, d1, d2) = (e(p[0], p[1]), e(p[1], p[2]), e(p[2], p[0]));
                (d0 >= 0.0 && d1 >= 0.0 && d2 >= 0.0) || (d0 <= 0.0 && d1 <= 0.0 && d2 <= 0.0)
            }
        }
    }
}

impl Texture {
    /// A texture for a `w_m` × `h_m` metre surface.
    pub fn generate(kind: TexKind, w_m: f64, h_m: f64, texels_per_m: f32, rng: &mut Rng) -> Texture {
        let tpm = texels_per_m;
        let w = ((w_m as f32 * tpm).ceil() as usize).clamp(4, 16384);
        let h = ((h_m as f32 * tpm).ceil() as usize).clamp(4, 16384);
        let look = Look::draw(kind, rng);
        let mut texels = vec![[0u8; 3]; w * h];
        texels.par_chunks_mut(w).enumerate().for_each(|(y, row)| look.row(y, tpm, row));
        // Shapes with sharp edges: the corner-like structure SIFT keys on.
        let area = (w_m * h_m) as f32;
        let density = match kind {
            TexKind::Wall => 26.0,
            TexKind::Floor => 14.0,
            TexKind::Ceiling => 8.0,
            TexKind::Furniture => 30.0,
            TexKind::Object => 250.0,
        };
        let n = ((area * density) as usize).clamp(2, 200_000);
        let (smin, smax) = match kind {
            TexKind::Object => (0.008f64, 0.05f64),
            _ => (0.015, 0.16),
        };
        for _ in 0..n {
            let size = (smin * (smax / smin).powf(rng.f64())) as f32;
            let cx = rng.range(0.0, w_m) as f32;
            let cy = rng.range(0.0, h_m) as f32;
            let shape = match rng.below(4) {
                0 => Shape::Disc { cx, cy, r: size },
                1 => Shape::Ring { cx, cy, r: size, w: size * rng.range(0.2, 0.5) as f32 },
                2 => {
                    let a = rng.range(0.0, std::f64::consts::PI) as f32;
                    Shape::Rect { cx, cy, hw: size, hh: size * rng.range(0.25, 1.0) as f32, c: a.cos(), s: a.sin() }
                }
                _ => {
                    let mut p = [(0.0f32, 0.0f32); 3];
                    for q in &mut p {
                        *q = (cx + size * rng.range(-1.0, 1.0) as f32, cy + size * rng.range(-1.0, 1.0) as f32);
                    }
                    Shape::Tri { p }
                }
            };
            let v = rng.f64() as f32;
            let colour = if rng.chance(0.5) {
                hsv(rng.f64() as f32, rng.range(0.3, 0.9) as f32, if v < 0.5 { v * 0.5 } else { 0.6 + 0.4 * v })
            } else {
                let g = if v < 0.5 { 0.05 + 0.2 * v } else { 0.75 + 0.25 * v };
                [g, g, g]
            };
            let c8 = to_u8(colour);
            let (x0, y0, x1, y1) = shape.bbox();
            let tx0 = ((x0 * tpm).floor().max(0.0)) as usize;
            let ty0 = ((y0 * tpm).floor().max(0.0)) as usize;
            let tx1 = ((x1 * tpm).ceil() as usize).min(w);
            let ty1 = ((y1 * tpm).ceil() as usize).min(h);
            for ty in ty0..ty1 {
                let vm = (ty as f32 + 0.5) / tpm;
                for tx in tx0..tx1 {
                    if shape.contains((tx as f32 + 0.5) / tpm, vm) {
                        texels[ty * w + tx] = c8;
                    }
                }
            }
        }
        let mut levels = vec![(w, h, texels)];
        while levels.last().is_some_and(|(lw, lh, _)| *lw > 1 || *lh > 1) && levels.len() < 14 {
            let (lw, lh, prev) = levels.last().unwrap();
            let (lw, lh) = (*lw, *lh);
            let (nw, nh) = (lw.div_ceil(2), lh.div_ceil(2));
            let mut next = vec![[0u8; 3]; nw * nh];
            next.par_chunks_mut(nw).enumerate().for_each(|(y, row)| {
                for (x, t) in row.iter_mut().enumerate() {
                    let mut acc = [0u32; 3];
                    let mut cnt = 0;
                    for dy in 0..2 {
                        for dx in 0..2 {
                            let (sx, sy) = (2 * x + dx, 2 * y + dy);
                            if sx < lw && sy < lh {
                                let p = prev[sy * lw + sx];
                                for c in 0..3 {
                                    acc[c] += p[c] as u32;
                                }
                                cnt += 1;
                            }
                        }
                    }
                    *t = [0, 1, 2].map(|c| ((acc[c] + cnt / 2) / cnt) as u8);
                }
            });
            levels.push((nw, nh, next));
        }
        Texture { levels, texels_per_m: tpm }
    }

    /// Bilinear sample at (u, v) metres; `footprint_m` is the size of the sample on the
    /// surface, which picks the mip level. Returns linear-ish RGB in [0, 1].
    #[inline]
    pub fn sample(&self, u: f32, v: f32, footprint_m: f32) -> [f32; 3] {
        let fp = (footprint_m * self.texels_per_m).max(1.0);
        // floor(log2(fp)) for fp ≥ 1: the float's exponent.
        let level = (((fp.to_bits() >> 23) & 0xff) as usize).saturating_sub(127).min(self.levels.len() - 1);
        let (w, h, tex) = &self.levels[level];
        let scale = self.texels_per_m / (1u32 << level) as f32;
        let x = (u * scale - 0.5).clamp(0.0, (*w - 1) as f32);
        let y = (v * scale - 0.5).clamp(0.0, (*h - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let a = tex[y0 * w + x0];
        let b = tex[y0 * w + x1];
        let c = tex[y1 * w + x0];
        let d = tex[y1 * w + x1];
        let mut out = [0.0f32; 3];
        for k in 0..3 {
            let ab = a[k] as f32 + (b[k] as f32 - a[k] as f32) * fx;
            let cd = c[k] as f32 + (d[k] as f32 - c[k] as f32) * fx;
            out[k] = (ab + (cd - ab) * fy) * (1.0 / 255.0);
        }
        out
    }

    pub fn num_texels(&self) -> usize {
        self.levels[0].0 * self.levels[0].1
    }
}

fn to_u8(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

impl Look {
    fn draw(kind: TexKind, rng: &mut Rng) -> Look {
        let seed = rng.next_u64() as u32;
        let hue = rng.f64() as f32;
        let (sat, val) = match kind {
            TexKind::Wall => (rng.range(0.05, 0.45), rng.range(0.45, 0.85)),
            TexKind::Floor => (rng.range(0.2, 0.6), rng.range(0.3, 0.65)),
            TexKind::Ceiling => (rng.range(0.0, 0.2), rng.range(0.6, 0.9)),
            TexKind::Furniture => (rng.range(0.25, 0.7), rng.range(0.3, 0.75)),
            TexKind::Object => (rng.range(0.6, 1.0), rng.range(0.5, 0.95)),
        };
        let base = hsv(hue, sat as f32, val as f32);
        let alt = hsv(hue + rng.range(0.15, 0.85) as f32, (sat as f32 * 1.2).min(1.0), (1.0 - val as f32).max(0.2));
        let amp = match kind {
            TexKind::Ceiling => 0.35,
            TexKind::Object => 0.5,
            _ => 0.6,
        };
        let octaves = [(0.6, amp * 0.35), (0.2, amp * 0.3), (0.06, amp * 0.25), (0.02, amp * 0.2)];
        let pattern = match (kind, rng.below(3)) {
            (TexKind::Floor, 0) => Pattern::Tiles { size: rng.range(0.25, 0.6) as f32, grout: 0.012 },
            (TexKind::Floor, _) => {
                Pattern::Planks { width: rng.range(0.1, 0.22) as f32, length: rng.range(0.8, 1.6) as f32 }
            }
            (TexKind::Wall, 0) | (TexKind::Furniture, 0) | (TexKind::Object, _) => {
                let period = rng.range(0.03, 0.25) as f32;
                let angle = rng.range(0.0, std::f64::consts::PI) as f32;
                Pattern::Stripes {
                    period,
                    cos: angle.cos(),
                    sin: angle.sin(),
                    duty: rng.range(0.2, 0.6) as f32,
                    contrast: rng.range(0.2, 0.6) as f32,
                }
            }
            _ => Pattern::None,
        };
        Look { seed, base, alt, octaves, pattern }
    }

    /// Texel row `y` of a texture with `tpm` texels per metre: the colour at each texel centre.
    /// The noise octaves are summed a whole row at a time (the lattice row and its hashes stay
    /// fixed along it), then the pattern is applied texel by texel; the arithmetic per texel is
    /// that of evaluating each texel on its own.
    fn row(&self, y: usize, tpm: f32, out: &mut [[u8; 3]]) {
        let vm = (y as f32 + 0.5) / tpm;
        let us: Vec<f32> = (0..out.len()).map(|x| (x as f32 + 0.5) / tpm).collect();
        let mut noise = vec![0.0f32; out.len()];
        for (k, &(scale, amp)) in self.octaves.iter().enumerate() {
            let yv = vm / scale;
            let yi = floor_i(yv);
            let fy = smooth(yv - yi as f32);
            let mut cell = Cell::EMPTY;
            for (n, &um) in noise.iter_mut().zip(&us) {
                let xv = um / scale;
                let xi = floor_i(xv);
                let fx = smooth(xv - xi as f32);
                if xi != cell.xi {
                    cell = Cell {
                        xi,
                        yi,
                        h: [
                            hash3(self.seed, xi, yi, k as u32),
                            hash3(self.seed, xi + 1, yi, k as u32),
                            hash3(self.seed, xi, yi + 1, k as u32),
                            hash3(self.seed, xi + 1, yi + 1, k as u32),
                        ],
                    };
                }
                let [a, b, c, d] = cell.h;
                let ab = a + (b - a) * fx;
                let cd = c + (d - c) * fx;
                *n += amp * ((ab + (cd - ab) * fy) - 0.5);
            }
        }
        let mut grain = Cell::EMPTY;
        for ((t, &um), &n) in out.iter_mut().zip(&us).zip(&noise) {
            *t = to_u8(self.pattern_colour(um, vm, n, &mut grain));
        }
    }

    /// The colour at (u, v) metres given the summed noise octaves `n` there.
    #[inline]
    fn pattern_colour(&self, u: f32, v: f32, n: f32, grain: &mut Cell) -> [f32; 3] {
        let mut mix = 0.0f32; // 0 = base, 1 = alt
        let mut shade = 1.0 + n;
        match self.pattern {
            Pattern::None => {}
            Pattern::Stripes { period, cos, sin, duty, contrast } => {
                let s = (u * cos + v * sin) / period;
                if (s - floor_i(s) as f32) < duty {
                    mix = contrast;
                }
            }
            Pattern::Planks { width, length } => {
                let row = floor_i(v / width) as f32;
                let off = hash3(self.seed, row as i32, 7, 99) * length;
                let col = floor_i((u + off) / length) as f32;
                let tone = hash3(self.seed, row as i32, col as i32, 98);
                shade *= 0.75 + 0.5 * tone;
                let fv = v / width - row;
                let fu = (u + off) / length - col;
                if fv < 0.06 || fu < 0.01 {
                    shade *= 0.35;
                }
                // Grain along the plank.
                shade *= 0.9 + 0.2 * value_noise(self.seed ^ 0x55, u / 0.08, v / 0.004, 9, grain);
            }
            Pattern::Tiles { size, grout } => {
                let (tu, tv) = (u / size, v / size);
                let (ftu, ftv) = (floor_i(tu), floor_i(tv));
                let (fu, fv) = ((tu - ftu as f32) * size, (tv - ftv as f32) * size);
                if fu < grout || fv < grout {
                    return [0.85, 0.85, 0.82];
                }
                let tone = hash3(self.seed, ftu, ftv, 97);
                mix = if tone < 0.3 { 0.7 } else { 0.0 };
                shade *= 0.85 + 0.3 * tone;
            }
        }
        [0, 1, 2].map(|k| (self.base[k] * (1.0 - mix) + self.alt[k] * mix) * shade)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The texel colour evaluated on its own with libm's floor, as the generator first did.
    fn reference_colour(look: &Look, u: f32, v: f32) -> [f32; 3] {
        let noise = |seed: u32, x: f32, y: f32, octave: u32| {
            let (xi, yi) = (x.floor(), y.floor());
            let (fx, fy) = (smooth(x - xi), smooth(y - yi));
            let (xi, yi) = (xi as i32, yi as i32);
            let (a, b) = (hash3(seed, xi, yi, octave), hash3(seed, xi + 1, yi, octave));
            let (c, d) = (hash3(seed, xi, yi + 1, octave), hash3(seed, xi + 1, yi + 1, octave));
            let ab = a + (b - a) * fx;
            let cd = c + (d - c) * fx;
            ab + (cd - ab) * fy
        };
        let mut n = 0.0;
        for (k, &(scale, amp)) in look.octaves.iter().enumerate() {
            n += amp * (noise(look.seed, u / scale, v / scale, k as u32) - 0.5);
        }
        let mut mix = 0.0f32;
        let mut shade = 1.0 + n;
        match look.pattern {
            Pattern::None => {}
            Pattern::Stripes { period, cos, sin, duty, contrast } => {
                let s = (u * cos + v * sin) / period;
                if s - s.floor() < duty {
                    mix = contrast;
                }
            }
            Pattern::Planks { width, length } => {
                let row = (v / width).floor();
                let off = hash3(look.seed, row as i32, 7, 99) * length;
                let col = ((u + off) / length).floor();
                let tone = hash3(look.seed, row as i32, col as i32, 98);
                shade *= 0.75 + 0.5 * tone;
                if v / width - row < 0.06 || (u + off) / length - col < 0.01 {
                    shade *= 0.35;
                }
                shade *= 0.9 + 0.2 * noise(look.seed ^ 0x55, u / 0.08, v / 0.004, 9);
            }
            Pattern::Tiles { size, grout } => {
                let (tu, tv) = (u / size, v / size);
                if (tu - tu.floor()) * size < grout || (tv - tv.floor()) * size < grout {
                    return [0.85, 0.85, 0.82];
                }
                let tone = hash3(look.seed, tu.floor() as i32, tv.floor() as i32, 97);
                mix = if tone < 0.3 { 0.7 } else { 0.0 };
                shade *= 0.85 + 0.3 * tone;
            }
        }
        [0, 1, 2].map(|k| (look.base[k] * (1.0 - mix) + look.alt[k] * mix) * shade)
    }

    #[test]
    fn row_evaluation_equals_per_texel_evaluation() {
        let mut rng = Rng::stream(3, "texture-test");
        let kinds = [TexKind::Wall, TexKind::Floor, TexKind::Ceiling, TexKind::Furniture, TexKind::Object];
        for round in 0..12 {
            let look = Look::draw(kinds[round % kinds.len()], &mut rng);
            let tpm = 150.0 + 20.0 * round as f32;
            let mut row = vec![[0u8; 3]; 700];
            for y in [0usize, 1, 17, 333, 901] {
                look.row(y, tpm, &mut row);
                let v = (y as f32 + 0.5) / tpm;
                for (x, t) in row.iter().enumerate() {
                    let u = (x as f32 + 0.5) / tpm;
                    assert_eq!(*t, to_u8(reference_colour(&look, u, v)), "round {round}, texel ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn floor_i_is_floor() {
        for x in [-3.5f32, -1.0, -0.25, -0.0, 0.0, 0.3, 1.0, 2.999, 1e6, -1e6, 123456.7] {
            assert_eq!(floor_i(x), x.floor() as i32, "{x}");
        }
    }
}
