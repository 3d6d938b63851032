//! The synthetic world: closed rooms (walls, floor, ceiling) with furniture-like boxes and a few
//! query objects (small textured boxes), each surface with its own texture; exact ray casting
//! against them. World frame: metres, z up (like a Matterport scan); rooms of a clip with breaks
//! are disjoint, so that the parts of the clip on either side of a break see nothing in common.

use nalgebra::Vector3;
use serde::Serialize;

use super::rng::Rng;
use super::texture::{TexKind, Texture};

/// What a box is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxKind {
    Furniture,
    Query,
}

/// A box standing upright, turned by `yaw` about the world z axis.
#[derive(Clone, Debug, Serialize)]
pub struct SceneBox {
    /// 1-based id, as written in the object-id buffer (0 = room surfaces).
    pub id: u16,
    pub kind: BoxKind,
    pub room: usize,
    pub title: String,
    pub center: [f64; 3],
    pub half_size: [f64; 3],
    pub yaw: f64,
    #[serde(skip)]
    tex: [usize; 6],
    #[serde(skip)]
    f: BoxF32,
}

#[derive(Clone, Debug, Default)]
struct BoxF32 {
    c: [f32; 3],
    h: [f32; 3],
    cos: f32,
    sin: f32,
    radius: f32,
}

/// An axis-aligned room; the camera is inside it.
#[derive(Clone, Debug, Serialize)]
pub struct Room {
    pub min: [f64; 3],
    pub max: [f64; 3],
    #[serde(skip)]
    tex: [usize; 6],
}

pub struct Scene {
    pub rooms: Vec<Room>,
    pub boxes: Vec<SceneBox>,
    textures: Vec<Texture>,
}

/// A ray hit: `t` is the ray parameter (the z-depth when the camera-frame direction has z = 1).
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    /// 0 for room surfaces, else the box id.
    pub object: u16,
    tex: u32,
    u: f32,
    v: f32,
    /// Cosine between the ray and the surface normal, and the Lambert shade.
    cos: f32,
    shade: f32,
}

impl Hit {
    /// The surface hit: one id per face of every room and box (its texture).
    #[inline]
    pub fn surface(&self) -> u32 {
        self.tex
    }
}

const LIGHT: [f32; 3] = [0.37, 0.52, 0.77];

const TITLES: [&str; 16] = [
    "toolbox",
    "cereal box",
    "shoe box",
    "speaker",
    "tissue box",
    "radio",
    "book",
    "game console",
    "kettle box",
    "first aid kit",
    "paint can box",
    "router",
    "lunch box",
    "jewellery box",
    "printer",
    "storage crate",
];

const COLOURS: [&str; 8] = ["red", "blue", "green", "yellow", "black", "white", "orange", "purple"];

/// Face `k` of a box/room: axis `k / 2`, sign `+` for even k.
/// A placed box: centre and half sizes.
type Placed = ([f64; 3], [f64; 3]);

/// Furniture along the four walls of the room `min`..`max` (`lx` × `ly`), not overlapping.
fn wall_furniture(rng: &mut Rng, min: [f64; 3], max: [f64; 3], lx: f64, ly: f64) -> Vec<Placed> {
    let mut placed: Vec<Placed> = Vec::new();
    for wall in 0..4 {
        let along_len = if wall < 2 { ly } else { lx };
        let mut pos = rng.range(0.1, 0.6);
        while pos < along_len - 0.6 {
            let kind = rng.below(3);
            let (width, depth, height) = match kind {
                0 => (rng.range(0.8, 1.6), rng.range(0.55, 0.8), rng.range(0.7, 0.9)),
                1 => (rng.range(0.5, 1.2), rng.range(0.35, 0.6), rng.range(1.1, 2.0)),
                _ => (rng.range(0.4, 0.9), rng.range(0.4, 0.7), rng.range(0.35, 0.6)),
            };
            if pos + width > along_len - 0.05 {
                break;
            }
            let gap = rng.range(0.02, 0.08);
            let a = pos + width / 2.0;
            let (cx, cy, hx, hy) = match wall {
                0 => (min[0] + gap + depth / 2.0, a, depth / 2.0, width / 2.0),
                1 => (max[0] - gap - depth / 2.0, a, depth / 2.0, width / 2.0),
                2 => (min[0] + a, gap + depth / 2.0, width / 2.0, depth / 2.0),
                _ => (min[0] + a, max[1] - gap - depth / 2.0, width / 2.0, depth / 2.0),
            };
            let c = [cx, cy, height / 2.0];
            let h = [hx, hy, height / 2.0];
            let overlaps = placed.iter().any(|(pc, ph)| {
                (pc[0] - c[0]).abs() < ph[0] + h[0] + 0.02 && (pc[1] - c[1]).abs() < ph[1] + h[1] + 0.02
            });
            if !overlaps && rng.chance(0.8) {
                placed.push((c, h));
            }
            pos += width + rng.range(0.2, 1.0);
        }
    }
    placed
}

/// Free-standing pieces (shelf units, pillars, screens) away from the walls: without
/// them a room is walls with furniture flush against them, nearly planar from the
/// middle, and COLMAP finds no initial pair with enough parallax (every pair came out
/// PLANAR_OR_PANORAMIC in the 27-frame rooms of a 90-frame clip with two breaks).
fn free_standing(rng: &mut Rng, placed: &mut Vec<Placed>, min: [f64; 3], max: [f64; 3], ly: f64) -> Vec<[f64; 2]> {
    let free = 2 + rng.below(2);
    let mut stands: Vec<[f64; 2]> = Vec::new();
    for _ in 0..60 {
        if stands.len() >= free {
            break;
        }
        let (w, d, height) = (rng.range(0.35, 0.8), rng.range(0.3, 0.5), rng.range(1.1, 2.1));
        let (x, y) = (rng.range(min[0] + 1.3, max[0] - 1.3), rng.range(1.3, ly - 1.3));
        let clear = |p: &[f64; 2]| ((p[0] - x).powi(2) + (p[1] - y).powi(2)).sqrt() > 1.8;
        let off_walls = placed
            .iter()
            .all(|(c, h)| (c[0] - x).abs() > h[0] + w / 2.0 + 0.9 || (c[1] - y).abs() > h[1] + d / 2.0 + 0.9);
        if stands.iter().all(clear) && off_walls {
            stands.push([x, y]);
            placed.push(([x, y, height / 2.0], [w / 2.0, d / 2.0, height / 2.0]));
        }
    }
    stands
}

fn face_dims(half: [f64; 3], k: usize) -> (f64, f64) {
    let a = k / 2;
    let (ua, va) = uv_axes(a);
    (2.0 * half[ua], 2.0 * half[va])
}

#[inline]
fn uv_axes(axis: usize) -> (usize, usize) {
    match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

impl Scene {
    /// Builds `num_rooms` disjoint rooms with furniture and `objects_per_room` query objects each.
    pub fn generate(seed: u64, num_rooms: usize, objects_per_room: usize, texels_per_m: f32) -> Scene {
        let mut rng = Rng::stream(seed, "scene");
        let mut tex_rng = Rng::stream(seed, "textures");
        let mut textures = Vec::new();
        let mut rooms = Vec::new();
        let mut boxes: Vec<SceneBox> = Vec::new();
        let mut title_pool: Vec<String> = Vec::new();
        for c in COLOURS {
            for t in TITLES {
                title_pool.push(format!("{c} {t}"));
            }
        }
        let mut ox = 0.0;
        for r in 0..num_rooms {
            let lx = rng.range(5.0, 7.0);
            let ly = rng.range(4.2, 6.0);
            let hz = rng.range(2.5, 3.0);
            let min = [ox, 0.0, 0.0];
            let max = [ox + lx, ly, hz];
            ox += lx + 3.0;
            let half = [lx / 2.0, ly / 2.0, hz / 2.0];
            let mut tex = [0; 6];
            for (k, t) in tex.iter_mut().enumerate() {
                let kind = match k {
                    4 => TexKind::Ceiling,
                    5 => TexKind::Floor,
                    _ => TexKind::Wall,
                };
                let (w, h) = face_dims(half, k);
                textures.push(Texture::generate(kind, w, h, texels_per_m, &mut tex_rng));
                *t = textures.len() - 1;
            }
            rooms.push(Room { min, max, tex });

            let mut placed = wall_furniture(&mut rng, min, max, lx, ly);
            let stands = free_standing(&mut rng, &mut placed, min, max, ly);
            // Sometimes a free-standing table in the middle.
            if rng.chance(0.5) {
                let c = [min[0] + lx / 2.0 + rng.range(-0.4, 0.4), ly / 2.0 + rng.range(-0.3, 0.3), 0.38];
                let h = [rng.range(0.3, 0.5), rng.range(0.25, 0.4), 0.38];
                let near = |p: &[f64; 2]| (p[0] - c[0]).abs() < h[0] + 1.0 && (p[1] - c[1]).abs() < h[1] + 1.0;
                if !stands.iter().any(near) {
                    placed.push((c, h));
                }
            }
            for (c, h) in &placed {
                let mut tex = [0; 6];
                for (k, t) in tex.iter_mut().enumerate() {
                    let (w, hh) = face_dims(*h, k);
                    textures.push(Texture::generate(TexKind::Furniture, w, hh, texels_per_m, &mut tex_rng));
                    *t = textures.len() - 1;
                }
                let id = boxes.len() as u16 + 1;
                boxes.push(SceneBox {
                    id,
                    kind: BoxKind::Furniture,
                    room: r,
                    title: "furniture".into(),
                    center: *c,
                    half_size: *h,
                    yaw: 0.0,
                    tex,
                    f: BoxF32::default(),
                });
            }

            // Query objects on furniture tops (or the floor when there is no room).
            let mut objs: Vec<([f64; 3], f64)> = Vec::new();
            let mut attempts = 0;
            while objs.len() < objects_per_room && attempts < 500 {
                attempts += 1;
                let size = [rng.range(0.12, 0.4), rng.range(0.1, 0.3), rng.range(0.08, 0.35)];
                let radius = (size[0].powi(2) + size[1].powi(2)).sqrt() / 2.0;
                let low: Vec<&([f64; 3], [f64; 3])> =
                    placed.iter().filter(|(c, h)| c[2] + h[2] < 1.3 && h[0].min(h[1]) > radius + 0.02).collect();
                let (x, y, z0) = if !low.is_empty() && attempts < 400 {
                    let (c, h) = low[rng.below(low.len())];
                    (
                        c[0] + rng.range(-(h[0] - radius), h[0] - radius),
                        c[1] + rng.range(-(h[1] - radius), h[1] - radius),
                        c[2] + h[2],
                    )
                } else {
                    (rng.range(min[0] + 0.3, max[0] - 0.3), rng.range(0.3, ly - 0.3), 0.0)
                };
                if z0 == 0.0
                    && placed.iter().any(|(c, h)| {
                        (c[0] - x).abs() < h[0] + radius + 0.05 && (c[1] - y).abs() < h[1] + radius + 0.05
                    })
                {
                    continue;
                }
                if objs.iter().any(|(p, rr)| ((p[0] - x).powi(2) + (p[1] - y).powi(2)).sqrt() < rr + radius + 0.05) {
                    continue;
                }
                let center = [x, y, z0 + size[2] / 2.0];
                objs.push((center, radius));
                let half = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
                let mut tex = [0; 6];
                for (k, t) in tex.iter_mut().enumerate() {
                    let (w, hh) = face_dims(half, k);
                    textures.push(Texture::generate(TexKind::Object, w, hh, texels_per_m.max(300.0), &mut tex_rng));
                    *t = textures.len() - 1;
                }
                let title = title_pool.remove(rng.below(title_pool.len()));
                let id = boxes.len() as u16 + 1;
                boxes.push(SceneBox {
                    id,
                    kind: BoxKind::Query,
                    room: r,
                    title,
                    center,
                    half_size: half,
                    yaw: rng.range(-std::f64::consts::PI, std::f64::consts::PI),
                    tex,
                    f: BoxF32::default(),
                });
            }
        }
        for b in &mut boxes {
            b.f = BoxF32 {
                c: b.center.map(|v| v as f32),
                h: b.half_size.map(|v| v as f32),
                cos: b.yaw.cos() as f32,
                sin: b.yaw.sin() as f32,
                radius: (b.half_size.iter().map(|v| v * v).sum::<f64>()).sqrt() as f32,
            };
        }
        Scene { rooms, boxes, textures }
    }

    /// The room containing `p` (by its floor plan), if any.
    pub fn room_of(&self, p: &Vector3<f64>) -> Option<usize> {
        self.rooms.iter().position(|r| p.x > r.min[0] && p.x < r.max[0] && p.y > r.min[1] && p.y < r.max[1])
    }

    /// Horizontal clearance from `p` to the nearest furniture or object box of `room`
    /// (negative inside one), and to the room walls.
    pub fn clearance(&self, room: usize, p: &Vector3<f64>) -> f64 {
        let r = &self.rooms[room];
        let mut d = (p.x - r.min[0]).min(r.max[0] - p.x).min(p.y - r.min[1]).min(r.max[1] - p.y);
        for b in self.boxes.iter().filter(|b| b.room == room) {
            let (c, s) = (b.yaw.cos(), b.yaw.sin());
            let (dx, dy) = (p.x - b.center[0], p.y - b.center[1]);
            let lx = (dx * c + dy * s).abs() - b.half_size[0];
            let ly = (-dx * s + dy * c).abs() - b.half_size[1];
            let out = (lx.max(0.0).powi(2) + ly.max(0.0).powi(2)).sqrt();
            let box_d = if lx > 0.0 || ly > 0.0 { out } else { lx.max(ly) };
            d = d.min(box_d);
        }
        d
    }

    /// The eight corners of a box in world coordinates.
    pub fn box_corners(b: &SceneBox) -> [Vector3<f64>; 8] {
        let (c, s) = (b.yaw.cos(), b.yaw.sin());
        let mut out = [Vector3::zeros(); 8];
        for (i, o) in out.iter_mut().enumerate() {
            let lx = if i & 1 == 0 { -b.half_size[0] } else { b.half_size[0] };
            let ly = if i & 2 == 0 { -b.half_size[1] } else { b.half_size[1] };
            let lz = if i & 4 == 0 { -b.half_size[2] } else { b.half_size[2] };
            *o = Vector3::new(b.center[0] + c * lx - s * ly, b.center[1] + s * lx + c * ly, b.center[2] + lz);
        }
        out
    }

    /// Boxes of `room` whose bounding sphere meets the cone (apex `o`, unit axis `axis`,
    /// half-angle `half_angle` radians).
    pub fn boxes_in_cone(&self, room: usize, o: [f32; 3], axis: [f32; 3], half_angle: f32, out: &mut Vec<u16>) {
        out.clear();
        for b in &self.boxes {
            if b.room != room {
                continue;
            }
            let v = [b.f.c[0] - o[0], b.f.c[1] - o[1], b.f.c[2] - o[2]];
            let dist = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            let r = b.f.radius * 1.01 + 1e-3;
            if dist <= r {
                out.push(b.id);
                continue;
            }
            let cos_v = ((v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2]) / dist).clamp(-1.0, 1.0);
            if cos_v.acos() <= half_angle + (r / dist).asin() + 1e-3 {
                out.push(b.id);
            }
        }
    }

    /// Casts a ray from inside `room`; `candidates` are the box ids that may be hit.
    #[inline]
    pub fn raycast(&self, room: usize, o: [f32; 3], d: [f32; 3], candidates: &[u16]) -> Hit {
        let r = &self.rooms[room];
        // Inside the room: the exit face.
        let mut best_t = f32::INFINITY;
        let mut best_axis = 0;
        let mut best_pos = true;
        for a in 0..3 {
            if d[a].abs() < 1e-12 {
                continue;
            }
            let (bound, pos) = if d[a] > 0.0 { (r.max[a] as f32, true) } else { (r.min[a] as f32, false) };
            let t = (bound - o[a]) / d[a];
            if t < best_t {
                best_t = t;
                best_axis = a;
                best_pos = pos;
            }
        }
        let mut obj = 0u16;
        let mut obj_axis = 0;
        let mut obj_pos = true;
        let mut obj_local = [0.0f32; 3];
        for &id in candidates {
            let b = &self.boxes[id as usize - 1].f;
            let (ox, oy, oz) = (o[0] - b.c[0], o[1] - b.c[1], o[2] - b.c[2]);
            let lo = [ox * b.cos + oy * b.sin, -ox * b.sin + oy * b.cos, oz];
            let ld = [d[0] * b.cos + d[1] * b.sin, -d[0] * b.sin + d[1] * b.cos, d[2]];
            let mut tn = f32::NEG_INFINITY;
            let mut tf = f32::INFINITY;
            let mut ax = 0;
            let mut pos = true;
            let mut miss = false;
            for a in 0..3 {
                if ld[a].abs() < 1e-12 {
                    if lo[a].abs() > b.h[a] {
                        miss = true;
                        break;
                    }
                    continue;
                }
                let inv = 1.0 / ld[a];
                let t1 = (-b.h[a] - lo[a]) * inv;
                let t2 = (b.h[a] - lo[a]) * inv;
                let (tmin, tmax, p) = if t1 < t2 { (t1, t2, false) } else { (t2, t1, true) };
                if tmin > tn {
                    tn = tmin;
                    ax = a;
                    pos = p;
                }
                tf = tf.min(tmax);
            }
            if miss || tn > tf || tn <= 1e-4 || tn >= best_t {
                continue;
            }
            best_t = tn;
            obj = id;
            obj_axis = ax;
            obj_pos = pos;
            obj_local = [lo[0] + ld[0] * tn, lo[1] + ld[1] * tn, lo[2] + ld[2] * tn];
        }
        let dn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if obj == 0 {
            let p = [o[0] + d[0] * best_t, o[1] + d[1] * best_t, o[2] + d[2] * best_t];
            let (ua, va) = uv_axes(best_axis);
            let face = best_axis * 2 + if best_pos { 0 } else { 1 };
            // Inward normal.
            let mut n = [0.0f32; 3];
            n[best_axis] = if best_pos { -1.0 } else { 1.0 };
            let cos = (d[best_axis] / dn).abs();
            let lam = n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2];
            Hit {
                t: best_t,
                object: 0,
                tex: r.tex[face] as u32,
                u: p[ua] - r.min[ua] as f32,
                v: r.max[va] as f32 - p[va],
                cos,
                shade: 0.7 + 0.3 * lam.abs(),
            }
        } else {
            let bx = &self.boxes[obj as usize - 1];
            let b = &bx.f;
            let (ua, va) = uv_axes(obj_axis);
            let face = obj_axis * 2 + if obj_pos { 0 } else { 1 };
            let mut nl = [0.0f32; 3];
            nl[obj_axis] = if obj_pos { 1.0 } else { -1.0 };
            let n = [nl[0] * b.cos - nl[1] * b.sin, nl[0] * b.sin + nl[1] * b.cos, nl[2]];
            let cos = ((n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / dn).abs();
            let lam = n[0] * LIGHT[0] + n[1] * LIGHT[1] + n[2] * LIGHT[2];
            Hit {
                t: best_t,
                object: obj,
                tex: bx.tex[face] as u32,
                u: obj_local[ua] + b.h[ua],
                v: b.h[va] - obj_local[va],
                cos,
                shade: 0.55 + 0.45 * lam.max(0.0),
            }
        }
    }

    /// The colour seen at a hit; `footprint` is the sample's size on the surface per unit `t`.
    #[inline]
    pub fn shade(&self, hit: &Hit, footprint_per_t: f32) -> [f32; 3] {
        let fp = hit.t * footprint_per_t / hit.cos.max(0.25);
        let c = self.textures[hit.tex as usize].sample(hit.u, hit.v, fp);
        [c[0] * hit.shade, c[1] * hit.shade, c[2] * hit.shade]
    }

    pub fn num_texels(&self) -> usize {
        self.textures.iter().map(|t| t.num_texels()).sum()
    }
}
