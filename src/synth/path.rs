//! The head-mounted camera path: in each room a walk through free-space waypoints (cubic
//! Hermite in time), with pauses, revisits of earlier waypoints, head turns and glances, a
//! look-around during pauses, step bob and sway. Between rooms (a "break") the camera faces a
//! bare surface at close range while it moves into the next room. With revisits a later part
//! walks again through a room an earlier part saw (its own walk, so from other viewpoints).
//! Fast head turns (whips of 60–110° in under half a second, a look away, a turn back) are laid
//! over the capped head motion when asked for (`--fast-turns`, `--preset hard`).
//!
//! Poses are `cam_from_world` with COLMAP's camera axes (x right, y down, z forward).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::rng::Rng;
use super::scene::Scene;
use crate::geometry::Rigid3;

const DT: f64 = 0.02;
/// Eye height above the floor (metres).
const EYE: f64 = 1.58;
/// Fastest head turn (radians per second).
const MAX_YAW_RATE: f64 = 0.6;

/// Camera pose from a position and yaw / pitch / roll (radians; world z up, yaw about z from
/// the x axis, pitch positive up).
pub fn look_pose(pos: &Vector3<f64>, yaw: f64, pitch: f64, roll: f64) -> Rigid3 {
    let f = Vector3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin());
    let up = Vector3::z();
    let r0 = f.cross(&up).normalize();
    let d0 = f.cross(&r0);
    let (c, s) = (roll.cos(), roll.sin());
    let r = r0 * c + d0 * s;
    let d = -r0 * s + d0 * c;
    // Rows of cam_from_world's rotation are the camera axes in world coordinates.
    let m = Matrix3::from_rows(&[r.transpose(), d.transpose(), f.transpose()]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Rigid3::new(rot, -(rot * pos))
}

struct Sample {
    pos: Vector3<f64>,
    yaw: f64,
    pitch: f64,
    roll: f64,
}

/// One room's walk, sampled every `DT` seconds from `t0`.
struct Walk {
    t0: f64,
    samples: Vec<Sample>,
}

impl Walk {
    fn at(&self, t: f64) -> (Vector3<f64>, f64, f64, f64) {
        let x = ((t - self.t0) / DT).clamp(0.0, (self.samples.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.samples.len() - 2);
        let a = x - i as f64;
        let (p, q) = (&self.samples[i], &self.samples[i + 1]);
        (
            p.pos * (1.0 - a) + q.pos * a,
            p.yaw * (1.0 - a) + q.yaw * a,
            p.pitch * (1.0 - a) + q.pitch * a,
            p.roll * (1.0 - a) + q.roll * a,
        )
    }

    fn pose(&self, t: f64) -> Rigid3 {
        let (p, y, pi, r) = self.at(t);
        look_pose(&p, y, pi, r)
    }
}

/// The whole clip's camera path.
pub struct CameraPath {
    walks: Vec<Walk>,
    /// Time ranges [start, end] of each walk's frames and of each break.
    seg_times: Vec<(f64, f64)>,
    /// Per frame: the room whose walk it belongs to, or `None` inside a break.
    pub frame_room: Vec<Option<usize>>,
    /// Per frame: the part of the clip (0-based, between breaks), or `None` inside a break.
    pub frame_part: Vec<Option<usize>>,
    /// Frames inside a fast head turn.
    pub fast_turn_frames: Vec<bool>,
    /// Frame ranges `[start, end)` of the breaks.
    pub breaks: Vec<(usize, usize)>,
    pub fps: f64,
}

/// Frames per break for a clip of `n` frames.
pub fn break_len(n: usize) -> usize {
    ((n as f64 * 0.06).round() as usize).clamp(4, 12)
}

fn smooth_series(v: &mut [f64], tau: f64) {
    let a = (DT / tau).min(1.0);
    for i in 1..v.len() {
        v[i] = v[i - 1] + a * (v[i] - v[i - 1]);
    }
    for i in (0..v.len().saturating_sub(1)).rev() {
        v[i] = v[i + 1] + a * (v[i] - v[i + 1]);
    }
}

impl CameraPath {
    /// `part_room[s]` is the room part `s` walks in (one part more than there are breaks);
    /// `fast_turns` is the number of fast head turns per 100 frames.
    pub fn generate(
        seed: u64,
        scene: &Scene,
        frames: usize,
        fps: f64,
        part_room: &[usize],
        fast_turns: f64,
    ) -> CameraPath {
        let breaks = part_room.len() - 1;
        let blen = if breaks > 0 { break_len(frames) } else { 0 };
        let walk_frames = frames - breaks * blen;
        let per = walk_frames / (breaks + 1);
        let extra = walk_frames % (breaks + 1);
        let mut frame_room = Vec::with_capacity(frames);
        let mut frame_part = Vec::with_capacity(frames);
        let mut whips: Vec<(f64, f64)> = Vec::new();
        let mut break_ranges = Vec::new();
        let mut seg_times = Vec::new();
        let mut walks = Vec::new();
        let mut start = 0usize;
        for (s, &room) in part_room.iter().enumerate() {
            let n = per + usize::from(s < extra);
            let (t0, t1) = (start as f64 / fps, (start + n - 1) as f64 / fps);
            seg_times.push((t0, t1));
            frame_room.extend(std::iter::repeat_n(Some(room), n));
            frame_part.extend(std::iter::repeat_n(Some(s), n));
            let mut walk = Walk::generate(seed, s, room, scene, t0 - 1.0, t1 + 1.0);
            whips.extend(walk.add_fast_turns(seed, s, t0, t1, fast_turns * n as f64 / 100.0));
            walks.push(walk);
            start += n;
            if s < breaks {
                break_ranges.push((start, start + blen));
                frame_room.extend(std::iter::repeat_n(None, blen));
                frame_part.extend(std::iter::repeat_n(None, blen));
                start += blen;
            }
        }
        let fast_turn_frames = (0..frames)
            .map(|f| {
                let t = f as f64 / fps;
                whips.iter().any(|&(a, b)| t >= a && t <= b)
            })
            .collect();
        CameraPath { walks, seg_times, frame_room, frame_part, fast_turn_frames, breaks: break_ranges, fps }
    }

    /// The camera pose at time `t` (seconds from frame 0).
    pub fn pose_at(&self, t: f64) -> Rigid3 {
        for (k, &(t0, t1)) in self.seg_times.iter().enumerate() {
            let next = self.seg_times.get(k + 1).map(|s| s.0);
            if t <= t1 + 0.5 / self.fps || next.is_none() || t < t0 {
                return self.walks[k].pose(t);
            }
            let tn = next.unwrap();
            if t < tn - 0.5 / self.fps {
                // Inside the break: move from this walk's end to the next walk's start.
                let a = ((t - t1) / (tn - t1)).clamp(0.0, 1.0);
                let a = a * a * (3.0 - 2.0 * a);
                let p = self.walks[k].pose(t1);
                let q = self.walks[k + 1].pose(tn);
                let rot = p.rotation.slerp(&q.rotation, a);
                let c = p.center() * (1.0 - a) + q.center() * a;
                return Rigid3::new(rot, -(rot * c));
            }
        }
        self.walks.last().unwrap().pose(t)
    }

    pub fn frame_pose(&self, i: usize) -> Rigid3 {
        self.pose_at(i as f64 / self.fps)
    }
}

impl Walk {
    /// The walk of part `part` in room `room` (the random stream is the part's, so a revisit
    /// of a room takes another walk through it).
    fn generate(seed: u64, part: usize, room: usize, scene: &Scene, t0: f64, t1: f64) -> Walk {
        let mut best: Option<(f64, Walk)> = None;
        for attempt in 0..40 {
            let mut rng = Rng::stream(seed, &format!("walk-{part}-{attempt}"));
            let w = Self::try_generate(&mut rng, room, scene, t0, t1);
            let worst = w.samples.iter().map(|s| scene.clearance(room, &s.pos)).fold(f64::INFINITY, f64::min);
            if worst >= 0.3 {
                return w;
            }
            if best.as_ref().is_none_or(|(b, _)| worst > *b) {
                best = Some((worst, w));
            }
        }
        best.unwrap().1
    }

    fn free_point(rng: &mut Rng, room: usize, scene: &Scene, min_clear: f64) -> Vector3<f64> {
        let r = &scene.rooms[room];
        let mut best = (f64::NEG_INFINITY, Vector3::new((r.min[0] + r.max[0]) / 2.0, r.max[1] / 2.0, 0.0));
        for _ in 0..200 {
            let p =
                Vector3::new(rng.range(r.min[0] + 0.8, r.max[0] - 0.8), rng.range(r.min[1] + 0.8, r.max[1] - 0.8), 0.0);
            let c = scene.clearance(room, &p);
            if c >= min_clear {
                return p;
            }
            if c > best.0 {
                best = (c, p);
            }
        }
        best.1
    }

    fn try_generate(rng: &mut Rng, room: usize, scene: &Scene, t0: f64, t1: f64) -> Walk {
        // Knots: (time, position, is_pause_end).
        let mut way: Vec<Vector3<f64>> = vec![Self::free_point(rng, room, scene, 0.75)];
        let mut knots: Vec<(f64, Vector3<f64>, bool)> = vec![(t0, way[0], true)];
        let mut t = t0;
        let mut pauses: Vec<(f64, f64)> = Vec::new();
        // Pauses are at most an eighth of a walk: standing still is a pure rotation, and a
        // short room walk (a few seconds between breaks) that is mostly standing gives COLMAP
        // no pair with parallax to start a model from.
        let max_pause = 0.125 * (t1 - t0);
        if rng.chance(0.3) && max_pause >= 2.0 {
            let d = rng.range(2.0, 3.0).min(max_pause);
            pauses.push((t + 1.0, t + 1.0 + d));
            t += d;
            knots.push((t, way[0], true));
        }
        while t < t1 {
            let cur = knots.last().unwrap().1;
            let next = if way.len() >= 3 && rng.chance(0.3) {
                way[rng.below(way.len() - 2)]
            } else {
                // Far enough, and not a sharp turn back (people walk on, then turn round).
                let prev_dir = knots.iter().rev().find(|k| (k.1 - cur).norm() > 1e-6).map(|k| (cur - k.1).normalize());
                let mut p = Self::free_point(rng, room, scene, 0.75);
                for _ in 0..30 {
                    let d = p - cur;
                    let straight = prev_dir.is_none_or(|pd| d.norm() < 1e-9 || pd.dot(&d.normalize()) > -0.2);
                    if d.norm() > 1.2 && straight {
                        break;
                    }
                    p = Self::free_point(rng, room, scene, 0.75);
                }
                way.push(p);
                p
            };
            let dist = (next - cur).norm().max(0.3);
            let speed = rng.range(0.45, 0.8);
            t += dist / speed;
            let pause = rng.chance(0.3) && max_pause >= 1.0;
            knots.push((t, next, pause));
            if pause {
                let d = rng.range(2.0, 3.5).min(max_pause);
                pauses.push((t, t + d));
                t += d;
                knots.push((t, next, true));
            }
        }
        let pos = hermite_positions(&knots, t0, t1);
        let num = pos.len();
        let _ = rng.f64();
        let (yaw, speed) = walking_yaw(&pos);
        // Head turns: slow random glances, plus a look-around during pauses.
        let glances: Vec<(f64, f64, f64)> = (0..3)
            .map(|_| (rng.range(0.06, 0.2), rng.range(0.04, 0.13), rng.range(0.0, std::f64::consts::TAU)))
            .collect();
        let pitch_w: Vec<(f64, f64, f64)> = (0..2)
            .map(|_| (rng.range(0.04, 0.1), rng.range(0.08, 0.25), rng.range(0.0, std::f64::consts::TAU)))
            .collect();
        let base_pitch = rng.range(-0.32, -0.18);
        let pause_dir: Vec<f64> = pauses.iter().map(|_| if rng.chance(0.5) { 1.0 } else { -1.0 }).collect();
        // Attention: now and then the head turns to look at one of the room's objects.
        let targets: Vec<Vector3<f64>> = scene
            .boxes
            .iter()
            .filter(|b| b.room == room && b.kind == super::scene::BoxKind::Query)
            .map(|b| Vector3::from(b.center))
            .collect();
        let mut looks: Vec<(f64, f64, usize)> = Vec::new();
        if !targets.is_empty() {
            let mut ta = t0 + rng.range(0.5, 2.5);
            while ta < t1 {
                let d = rng.range(1.5, 2.5);
                looks.push((ta, ta + d, rng.below(targets.len())));
                ta += d + rng.range(1.0, 3.0);
            }
        }
        let mut dist = 0.0;
        let mut samples = Vec::with_capacity(num);
        for i in 0..num {
            let ts = t0 + i as f64 * DT;
            if i > 0 {
                dist += (pos[i] - pos[i - 1]).norm();
            }
            let mut y = yaw[i];
            for &(amp, f, ph) in &glances {
                y += amp * (std::f64::consts::TAU * f * ts + ph).sin();
            }
            for (p, &(a, b)) in pauses.iter().enumerate() {
                if ts > a && ts < b {
                    let s = (ts - a) / (b - a);
                    y += pause_dir[p] * 0.45 * (std::f64::consts::PI * s).sin().powi(2);
                }
            }
            let mut pitch = base_pitch;
            for &(amp, f, ph) in &pitch_w {
                pitch += amp * (std::f64::consts::TAU * f * ts + ph).sin();
            }
            for &(a, b, k) in &looks {
                if ts > a && ts < b {
                    let w = (std::f64::consts::PI * (ts - a) / (b - a)).sin().powi(2);
                    let v = targets[k] - Vector3::new(pos[i].x, pos[i].y, EYE);
                    let mut dy = v.y.atan2(v.x) - y;
                    dy = (dy + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                    let target_pitch = v.z.atan2(v.xy().norm()).clamp(-0.9, 0.2);
                    y += w * dy.clamp(-0.9, 0.9);
                    pitch += w * (target_pitch - pitch);
                }
            }
            let walking = (speed[i] / 0.5).min(1.0);
            let stride = 0.7;
            let bob = 0.022 * walking * (std::f64::consts::TAU * dist / (stride / 2.0) * 0.5).cos();
            let sway = 0.012 * walking * (std::f64::consts::TAU * dist / stride).sin();
            let roll = 0.02 * (std::f64::consts::TAU * dist / stride).sin() * walking + 0.01 * (0.37 * ts).sin();
            let right = Vector3::new(yaw[i].sin(), -yaw[i].cos(), 0.0);
            let p = Vector3::new(pos[i].x, pos[i].y, EYE + bob) + right * sway;
            samples.push(Sample { pos: p, yaw: y, pitch: pitch + 0.01 * bob, roll });
        }
        limit_yaw_rate(&mut samples);
        Walk { t0, samples }
    }

    /// Lays about `count` fast head turns over the walk's frames in [t0, t1]: the head whips
    /// 60–110° to one side in 0.3–0.45 s (3–5 rad/s, ten times the walk's cap), looks there for
    /// 0.6–1.4 s and whips back, as a person turning to a sound does. The frames in between see
    /// little of what their neighbours see and are blurred by the motion. Returns the time
    /// ranges of the turns. Its own random stream, so a clip without turns is unchanged.
    fn add_fast_turns(&mut self, seed: u64, part: usize, t0: f64, t1: f64, count: f64) -> Vec<(f64, f64)> {
        let mut rng = Rng::stream(seed, &format!("fast-turns-{part}"));
        let n = count.floor() as usize + usize::from(rng.chance(count.fract()));
        let mut out: Vec<(f64, f64)> = Vec::new();
        for _ in 0..n {
            let (whip, hold, back) = (rng.range(0.3, 0.45), rng.range(0.6, 1.4), rng.range(0.3, 0.45));
            let len = whip + hold + back;
            if t1 - t0 < len + 3.0 {
                break;
            }
            let a = rng.range(t0 + 1.5, t1 - len - 1.0);
            if out.iter().any(|&(s, e)| a < e + 2.0 && a + len > s - 2.0) {
                continue;
            }
            let amp = rng.range(60f64, 110.0).to_radians() * if rng.chance(0.5) { 1.0 } else { -1.0 };
            for (i, s) in self.samples.iter_mut().enumerate() {
                let t = self.t0 + i as f64 * DT;
                let w = if t <= a || t >= a + len {
                    0.0
                } else if t < a + whip {
                    let x = (t - a) / whip;
                    x * x * (3.0 - 2.0 * x)
                } else if t <= a + whip + hold {
                    1.0
                } else {
                    let x = (a + len - t) / back;
                    x * x * (3.0 - 2.0 * x)
                };
                s.yaw += amp * w;
            }
            out.push((a, a + len));
        }
        out
    }
}

/// Positions every DT from t0 along a Hermite spline through the knots (time, position,
/// pause end), with zero tangents at pause knots.
fn hermite_positions(knots: &[(f64, Vector3<f64>, bool)], t0: f64, t1: f64) -> Vec<Vector3<f64>> {
    let n = knots.len();
    let mut tang = vec![Vector3::zeros(); n];
    for k in 1..n.saturating_sub(1) {
        let same_prev = (knots[k].1 - knots[k - 1].1).norm() < 1e-9;
        let same_next = (knots[k + 1].1 - knots[k].1).norm() < 1e-9;
        if !(knots[k].2 || same_prev || same_next) {
            tang[k] = (knots[k + 1].1 - knots[k - 1].1) / (knots[k + 1].0 - knots[k - 1].0) * 0.8;
        }
    }
    let num = ((t1 - t0) / DT).ceil() as usize + 2;
    let mut pos = Vec::with_capacity(num);
    let mut k = 0;
    for i in 0..num {
        let ts = t0 + i as f64 * DT;
        while k + 2 < n && ts > knots[k + 1].0 {
            k += 1;
        }
        let (ta, pa) = (knots[k].0, knots[k].1);
        let (tb, pb) = (knots[(k + 1).min(n - 1)].0, knots[(k + 1).min(n - 1)].1);
        let h = (tb - ta).max(1e-9);
        let s = ((ts - ta) / h).clamp(0.0, 1.0);
        let (s2, s3) = (s * s, s * s * s);
        let p = pa * (2.0 * s3 - 3.0 * s2 + 1.0)
            + tang[k] * h * (s3 - 2.0 * s2 + s)
            + pb * (-2.0 * s3 + 3.0 * s2)
            + tang[(k + 1).min(n - 1)] * h * (s3 - s2);
        pos.push(p);
    }
    pos
}

/// Walking direction (held while standing still, unwrapped and smoothed) and speed per sample.
fn walking_yaw(pos: &[Vector3<f64>]) -> (Vec<f64>, Vec<f64>) {
    let num = pos.len();
    let mut yaw = vec![0.0; num];
    let mut speed = vec![0.0; num];
    let mut last = 0.0;
    for i in 0..num {
        let (a, b) = (pos[i.saturating_sub(2)], pos[(i + 2).min(num - 1)]);
        if (b - a).norm() > 1e-3 {
            last = (b - a).y.atan2((b - a).x);
            break;
        }
    }
    for i in 0..num {
        let (a, b) = (pos[i.saturating_sub(2)], pos[(i + 2).min(num - 1)]);
        let v = (b - a) / (DT * ((i + 2).min(num - 1) - i.saturating_sub(2)) as f64);
        speed[i] = v.norm();
        if speed[i] > 0.15 {
            let mut y = v.y.atan2(v.x);
            while y - last > std::f64::consts::PI {
                y -= std::f64::consts::TAU;
            }
            while y - last < -std::f64::consts::PI {
                y += std::f64::consts::TAU;
            }
            last = y;
        }
        yaw[i] = last;
    }
    smooth_series(&mut yaw, 0.6);
    (yaw, speed)
}

/// Head turns faster than MAX_YAW_RATE are slowed down (a sequential matcher needs overlap
/// between neighbouring frames), then smoothed again.
fn limit_yaw_rate(samples: &mut [Sample]) {
    let mut yaws: Vec<f64> = samples.iter().map(|s| s.yaw).collect();
    let max_step = MAX_YAW_RATE * DT;
    for i in 1..yaws.len() {
        let d = (yaws[i] - yaws[i - 1]).clamp(-max_step, max_step);
        yaws[i] = yaws[i - 1] + d;
    }
    smooth_series(&mut yaws, 0.15);
    for (s, y) in samples.iter_mut().zip(yaws) {
        s.yaw = y;
    }
}
