//! Rendering one frame: exact ray casting through every pixel with the camera model's
//! unprojection (a ray table computed once per camera), n×n supersampling for anti-aliasing
//! where a pixel straddles an edge between surfaces (inside one surface the mip-mapped texture
//! at the pixel's footprint already is the filtered colour), optional motion blur (several
//! exposures along the path, one prefiltered pixel-centre sample per pixel each),
//! per-pixel z-depth and object ids from the ray through the pixel centre. Rays are culled per
//! 16×16 tile against the boxes' bounding spheres.

use nalgebra::{Vector2, Vector3};

use super::camera::Intrinsics;
use super::scene::Scene;
use crate::geometry::Rigid3;

const TILE: usize = 16;
/// Distance of the bare surface seen during a break (metres along the optical axis).
pub const BREAK_SURFACE_DEPTH: f32 = 0.25;

/// Camera-frame rays (z = 1) for the sub-samples and the pixel centres, and per-tile cones.
pub struct RayTable {
    pub width: usize,
    pub height: usize,
    pub ss: usize,
    /// (W·ss) × (H·ss) sub-sample rays, row-major.
    sub: Vec<[f32; 3]>,
    /// W × H pixel-centre rays.
    centre: Vec<[f32; 3]>,
    /// Per tile: unit axis and half-angle.
    cones: Vec<([f32; 3], f32)>,
    tiles_x: usize,
    /// Sample footprint per unit depth (metres per metre), roughly 1/(f·ss).
    pub footprint: f32,
}

fn ray(cam: &Intrinsics, u: f64, v: f64) -> [f32; 3] {
    let r = cam.unproject(&Vector2::new(u, v)).unwrap_or_else(|| Vector3::new(0.0, 0.0, 1.0));
    [r.x as f32, r.y as f32, 1.0]
}

fn unit(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

impl RayTable {
    pub fn new(cam: &Intrinsics, ss: usize) -> RayTable {
        let (w, h) = (cam.width, cam.height);
        let mut sub = Vec::with_capacity(w * h * ss * ss);
        for y in 0..h * ss {
            for x in 0..w * ss {
                let u = (x as f64 + 0.5) / ss as f64;
                let v = (y as f64 + 0.5) / ss as f64;
                sub.push(ray(cam, u, v));
            }
        }
        let mut centre = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                centre.push(ray(cam, x as f64 + 0.5, y as f64 + 0.5));
            }
        }
        let tiles_x = w.div_ceil(TILE);
        let tiles_y = h.div_ceil(TILE);
        let mut cones = Vec::with_capacity(tiles_x * tiles_y);
        for ty in 0..tiles_y {
            for tx in 0..tiles_x {
                let (x0, y0) = (tx * TILE, ty * TILE);
                let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                let mut axis = [0.0f32; 3];
                for (px, py) in [(x0, y0), (x1 - 1, y0), (x0, y1 - 1), (x1 - 1, y1 - 1)] {
                    let r = unit(centre[py * w + px]);
                    for k in 0..3 {
                        axis[k] += r[k];
                    }
                }
                let axis = unit(axis);
                let mut max_angle = 0.0f32;
                for sy in y0 * ss..y1 * ss {
                    for sx in x0 * ss..x1 * ss {
                        let r = unit(sub[sy * w * ss + sx]);
                        let c = (r[0] * axis[0] + r[1] * axis[1] + r[2] * axis[2]).clamp(-1.0, 1.0);
                        max_angle = max_angle.max(c.acos());
                    }
                }
                cones.push((axis, max_angle + 1e-3));
            }
        }
        let footprint = (1.0 / (cam.focal() * ss as f64)) as f32;
        RayTable { width: w, height: h, ss, sub, centre, cones, tiles_x, footprint }
    }
}

/// What one frame produced.
pub struct FrameImage {
    pub rgb: Vec<u8>,
    /// z-depth in metres per pixel (ray through the pixel centre).
    pub depth: Vec<f32>,
    /// Object id per pixel centre (0 = room surfaces / nothing).
    pub ids: Vec<u16>,
}

struct Cam {
    r: [[f32; 3]; 3],
    o: [f32; 3],
}

impl Cam {
    fn new(cam_from_world: &Rigid3) -> Cam {
        let m = cam_from_world.rotation.to_rotation_matrix();
        let m = m.matrix();
        let c = cam_from_world.center();
        // world_from_cam rotation = transpose: column j of R^T = row j of R.
        let mut r = [[0.0f32; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = m[(j, i)] as f32;
            }
        }
        Cam { r, o: [c.x as f32, c.y as f32, c.z as f32] }
    }

    #[inline]
    fn dir(&self, d: &[f32; 3]) -> [f32; 3] {
        let r = &self.r;
        [
            r[0][0] * d[0] + r[0][1] * d[1] + r[0][2] * d[2],
            r[1][0] * d[0] + r[1][1] * d[1] + r[1][2] * d[2],
            r[2][0] * d[0] + r[2][1] * d[1] + r[2][2] * d[2],
        ]
    }
}

/// Renders a frame seen from `exposures` (one pose for a sharp frame, several along the path
/// for motion blur; ids and depth come from the middle one) inside `room`; `None` renders the
/// bare close-up surface of a break.
pub fn render(scene: &Scene, table: &RayTable, exposures: &[Rigid3], room: Option<usize>, gain: f32) -> FrameImage {
    let (w, h, ss) = (table.width, table.height, table.ss);
    let mut rgb = vec![0u8; w * h * 3];
    let mut depth = vec![0.0f32; w * h];
    let mut ids = vec![0u16; w * h];
    let Some(room) = room else {
        for y in 0..h {
            for x in 0..w {
                let g = (0.52 + 0.06 * x as f32 / w as f32 + 0.04 * y as f32 / h as f32) * gain;
                let i = y * w + x;
                rgb[i * 3] = to_u8(g * 0.97);
                rgb[i * 3 + 1] = to_u8(g);
                rgb[i * 3 + 2] = to_u8(g * 0.93);
                depth[i] = BREAK_SURFACE_DEPTH;
            }
        }
        return FrameImage { rgb, depth, ids };
    };
    let tiles_y = h.div_ceil(TILE);
    let sub_w = w * ss;
    let nsub = ss * ss;
    let tiles: Vec<(usize, usize, usize, usize)> = (0..tiles_y)
        .flat_map(|ty| (0..table.tiles_x).map(move |tx| (tx * TILE, ty * TILE)))
        .map(|(x0, y0)| (x0, y0, (x0 + TILE).min(w), (y0 + TILE).min(h)))
        .collect();
    // Boxes that rays of each tile may hit (bounding spheres against the tile's cone).
    let candidates = |cam: &Cam| -> Vec<Vec<u16>> {
        table
            .cones
            .iter()
            .map(|&(axis, half)| {
                let mut c = Vec::new();
                scene.boxes_in_cone(room, cam.o, unit(cam.dir(&axis)), half, &mut c);
                c
            })
            .collect()
    };
    // The sub-samples of pixel (x, y), shaded and summed.
    let supersample = |cam: &Cam, cand: &[u16], x: usize, y: usize| {
        let mut c = [0.0f32; 3];
        for sy in 0..ss {
            let row = (y * ss + sy) * sub_w;
            for sx in 0..ss {
                let d = cam.dir(&table.sub[row + x * ss + sx]);
                let s = scene.shade(&scene.raycast(room, cam.o, d, cand), table.footprint);
                c[0] += s[0];
                c[1] += s[1];
                c[2] += s[2];
            }
        }
        c
    };
    if let [pose] = exposures {
        // A sharp frame. First the ray through every pixel centre (depth, ids, and the colour of
        // pixels that lie inside one surface); then the pixels on an edge between surfaces
        // (a neighbour's centre sees another face) get n×n sub-samples. Inside a surface the
        // centre sample, with the mip level of the whole pixel's footprint, already is the
        // average the sub-samples would give (the next mip level is their box filter).
        let cam = Cam::new(pose);
        let cands = candidates(&cam);
        let mut hits = Vec::with_capacity(w * h);
        hits.resize(w * h, None);
        for (&(x0, y0, x1, y1), cand) in tiles.iter().zip(&cands) {
            for y in y0..y1 {
                for x in x0..x1 {
                    let hit = scene.raycast(room, cam.o, cam.dir(&table.centre[y * w + x]), cand);
                    depth[y * w + x] = hit.t;
                    ids[y * w + x] = hit.object;
                    hits[y * w + x] = Some(hit);
                }
            }
        }
        let hits: Vec<_> = hits.into_iter().map(|h| h.expect("every pixel is cast")).collect();
        let pixel_footprint = table.footprint * ss as f32;
        let inv = 1.0 / nsub as f32;
        for (&(x0, y0, x1, y1), cand) in tiles.iter().zip(&cands) {
            for y in y0..y1 {
                let (ya, yb) = (y.saturating_sub(1), (y + 1).min(h - 1));
                for x in x0..x1 {
                    let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
                    let hit = &hits[y * w + x];
                    let surface = hit.surface();
                    let edge = (ya..=yb).any(|ny| (xa..=xb).any(|nx| hits[ny * w + nx].surface() != surface));
                    let c = if edge {
                        supersample(&cam, cand, x, y).map(|v| v * inv)
                    } else {
                        scene.shade(hit, pixel_footprint)
                    };
                    let i = y * w + x;
                    rgb[i * 3] = to_u8(c[0] * gain);
                    rgb[i * 3 + 1] = to_u8(c[1] * gain);
                    rgb[i * 3 + 2] = to_u8(c[2] * gain);
                }
            }
        }
        return FrameImage { rgb, depth, ids };
    }
    // Motion blur: the exposures along the path are averaged, one pixel-centre ray per pixel
    // each, shaded at the mip level of the whole pixel's footprint (a prefiltered sample, as
    // inside a surface of a sharp frame); depth and ids from the middle exposure. Sampling the
    // finer sub-sample mip level at rotating sub-sample positions instead left aliasing noise
    // that made blurred frames score as sharp by the variance of the Laplacian.
    let mid = exposures.len() / 2;
    let pixel_footprint = table.footprint * ss as f32;
    let mut acc = vec![[0.0f32; 3]; w * h];
    for (e, pose) in exposures.iter().enumerate() {
        let cam = Cam::new(pose);
        let cands = candidates(&cam);
        for (&(x0, y0, x1, y1), cand) in tiles.iter().zip(&cands) {
            for y in y0..y1 {
                for x in x0..x1 {
                    let hit = scene.raycast(room, cam.o, cam.dir(&table.centre[y * w + x]), cand);
                    let s = scene.shade(&hit, pixel_footprint);
                    let a = &mut acc[y * w + x];
                    a[0] += s[0];
                    a[1] += s[1];
                    a[2] += s[2];
                    if e == mid {
                        depth[y * w + x] = hit.t;
                        ids[y * w + x] = hit.object;
                    }
                }
            }
        }
    }
    let norm = gain / exposures.len() as f32;
    for (i, a) in acc.iter().enumerate() {
        rgb[i * 3] = to_u8(a[0] * norm);
        rgb[i * 3 + 1] = to_u8(a[1] * norm);
        rgb[i * 3 + 2] = to_u8(a[2] * norm);
    }
    FrameImage { rgb, depth, ids }
}

#[inline]
fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}
