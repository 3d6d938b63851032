//! Ground truth in Ego4D's layouts: which query object is visible where (from the object-id
//! buffer), the query frames and response tracks, the VQ3D annotation file with the prepared
//! `gt_3d_vec_*` keys, the VQ2D query / annotation / prediction files, and intrinsics.
//!
//! Frames of reference (as in Ego4D): the poses live in the world frame (the scan's frame,
//! z up); the 3D annotations are boxes in the *annotation* frame, and
//! `world = Rz(−90°) · annotation`, i.e. annotation (x, y, z) is world (y, −x, z)
//! (`Rz_90` in Ego4D's `bounding_box.py`). `gt_3d_vec_world_k` is the annotation centre as
//! Ego4D's `prepare_ground_truth_for_queries.py` writes it (the box's `position`, annotation
//! frame); `mp_gt_3d_vec_world_k` is the same point in the world frame (EgoLoc's key);
//! `gt_3d_vec_k` is the centre in the query frame's camera coordinates (x right, y down,
//! z forward, metres), computed with the true query-frame pose; `mp_gt_3d_vec_{k-1}` repeats
//! it under EgoLoc's 0-based key.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde_json::{Value, json};

use super::camera::Intrinsics;
use super::rng::Rng;
use super::scene::{BoxKind, Scene, SceneBox};
use crate::geometry::Rigid3;

/// A query object's pixels in one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObjectPixels {
    pub id: u16,
    pub count: u32,
    /// Inclusive pixel-index bounds of the visible pixels.
    pub xmin: u32,
    pub ymin: u32,
    pub xmax: u32,
    pub ymax: u32,
}

/// Pixel statistics of every query object seen in a frame (ordered by id).
pub fn object_pixels(ids: &[u16], width: usize, scene: &Scene) -> Vec<ObjectPixels> {
    let mut map: BTreeMap<u16, ObjectPixels> = BTreeMap::new();
    for (i, &id) in ids.iter().enumerate() {
        if id == 0 || scene.boxes[id as usize - 1].kind != BoxKind::Query {
            continue;
        }
        let (x, y) = ((i % width) as u32, (i / width) as u32);
        let e = map.entry(id).or_insert(ObjectPixels { id, count: 0, xmin: x, ymin: y, xmax: x, ymax: y });
        e.count += 1;
        e.xmin = e.xmin.min(x);
        e.xmax = e.xmax.max(x);
        e.ymin = e.ymin.min(y);
        e.ymax = e.ymax.max(y);
    }
    map.into_values().collect()
}

/// A box in pixels, Ego4D's VQ2D style: `x1 ≤ u ≤ x2`, `y1 ≤ v ≤ y2` with COLMAP's pixel
/// convention (pixel i covers [i, i+1]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PixelBox {
    pub fno: usize,
    pub x1: i64,
    pub y1: i64,
    pub x2: i64,
    pub y2: i64,
}

/// One generated query.
#[derive(Clone, Debug)]
pub struct Query {
    pub query_set: String,
    pub dataset_uid: String,
    pub object: u16,
    pub title: String,
    pub query_frame: usize,
    /// The ground-truth response track: the last contiguous run of frames before the query
    /// frame where the object is visible.
    pub track: Vec<PixelBox>,
    pub predicted: Vec<PixelBox>,
    pub visual_crop: PixelBox,
}

/// Whether an object counts as visible in a frame: enough pixels, and its true centre
/// projects inside the box of its visible pixels.
pub fn visible_box(
    px: &ObjectPixels,
    fno: usize,
    b: &SceneBox,
    pose: &Rigid3,
    cam: &Intrinsics,
    min_pixels: u32,
) -> Option<PixelBox> {
    if px.count < min_pixels {
        return None;
    }
    let c = pose.transform_point(&Vector3::from(b.center));
    let uv = cam.project(&c)?;
    let pb = PixelBox { fno, x1: px.xmin as i64, y1: px.ymin as i64, x2: px.xmax as i64 + 1, y2: px.ymax as i64 + 1 };
    let inside = uv.x >= pb.x1 as f64 && uv.x <= pb.x2 as f64 && uv.y >= pb.y1 as f64 && uv.y <= pb.y2 as f64;
    inside.then_some(pb)
}

/// Which part of the clip (between breaks) and which room each frame is in; with
/// `prefer_cross`, every second query prefers a query frame in a later visit of the room of its
/// response track ("where did I last see it?" asked on the way back).
pub struct Visits<'a> {
    pub part: &'a [Option<usize>],
    pub room: &'a [Option<usize>],
    pub prefer_cross: bool,
}

impl Visits<'_> {
    /// Query frame `q` and response-track frame `t` are in different visits of one room.
    pub fn cross(&self, q: usize, t: usize) -> bool {
        self.part[q] != self.part[t] && self.room[q].is_some() && self.room[q] == self.room[t]
    }

    pub fn is_cross(&self, q: &Query) -> bool {
        q.track.last().is_some_and(|t| self.cross(q.query_frame, t.fno))
    }
}

/// Chooses up to `num_queries` queries. `pixels[f]` are the object statistics of frame f;
/// `usable[f]` says whether f may be a query frame (not inside a break).
#[allow(clippy::too_many_arguments)]
pub fn choose_queries(
    seed: u64,
    scene: &Scene,
    poses: &[Rigid3],
    cam: &Intrinsics,
    pixels: &[Vec<ObjectPixels>],
    usable: &[bool],
    visits: &Visits,
    num_queries: usize,
    track_noise_px: f64,
    track_miss: f64,
) -> Vec<Query> {
    let mut rng = Rng::stream(seed, "queries");
    let n = poses.len();
    let min_pixels = ((cam.width * cam.height) as f64 * 0.0004).round().max(12.0) as u32;
    let mut objects: Vec<&SceneBox> = scene.boxes.iter().filter(|b| b.kind == BoxKind::Query).collect();
    // Deterministic shuffle.
    for i in (1..objects.len()).rev() {
        objects.swap(i, rng.below(i + 1));
    }
    let mut out = Vec::new();
    for b in objects {
        if out.len() >= num_queries {
            break;
        }
        let vis: Vec<Option<PixelBox>> = (0..n)
            .map(|f| {
                pixels[f].iter().find(|p| p.id == b.id).and_then(|p| visible_box(p, f, b, &poses[f], cam, min_pixels))
            })
            .collect();
        let seen: Vec<bool> = (0..n).map(|f| pixels[f].iter().any(|p| p.id == b.id)).collect();
        // Candidate query frames: after a visible run of ≥ 2 frames, where the object is not
        // seen at all; failing that, where it is not visible (a few pixels at most, or its
        // centre out of view).
        let candidates = |strict: bool| {
            let mut cands: Vec<(usize, usize, usize)> = Vec::new();
            let mut last_run: Option<(usize, usize)> = None;
            for f in 0..n {
                if vis[f].is_some() {
                    last_run = match last_run {
                        Some((s, e)) if e + 1 == f => Some((s, f)),
                        _ => Some((f, f)),
                    };
                } else if let Some((s, e)) = last_run
                    && usable[f]
                    && (!strict || !seen[f])
                    && e + 1 - s >= 2
                {
                    cands.push((f, s, e));
                }
            }
            cands
        };
        let mut cands = candidates(true);
        if cands.is_empty() {
            cands = candidates(false);
        }
        if visits.prefer_cross && out.len() % 2 == 1 {
            let cross: Vec<(usize, usize, usize)> =
                cands.iter().copied().filter(|&(q, _, e)| visits.cross(q, e)).collect();
            if !cross.is_empty() {
                cands = cross;
            }
        }
        if cands.is_empty() {
            continue;
        }
        let (q, s, e) = cands[rng.below(cands.len())];
        let track: Vec<PixelBox> = (s..=e).map(|f| vis[f].unwrap()).collect();
        let mut predicted = Vec::new();
        for (k, bx) in track.iter().enumerate() {
            let keep = k + 1 == track.len() || !rng.chance(track_miss);
            let mut p = *bx;
            if track_noise_px > 0.0 {
                p.x1 = (p.x1 as f64 + track_noise_px * rng.normal()).round() as i64;
                p.x2 = (p.x2 as f64 + track_noise_px * rng.normal()).round() as i64;
                p.y1 = (p.y1 as f64 + track_noise_px * rng.normal()).round() as i64;
                p.y2 = (p.y2 as f64 + track_noise_px * rng.normal()).round() as i64;
                if p.x2 <= p.x1 {
                    p.x2 = p.x1 + 1;
                }
                if p.y2 <= p.y1 {
                    p.y2 = p.y1 + 1;
                }
            }
            if keep {
                predicted.push(p);
            }
        }
        // Visual crop: the largest view of the object outside the track (else inside).
        let area = |p: &PixelBox| (p.x2 - p.x1) * (p.y2 - p.y1);
        let crop = (0..n)
            .filter(|f| *f < s || *f > e)
            .filter_map(|f| vis[f])
            .max_by_key(|p| (area(p), std::cmp::Reverse(p.fno)))
            .unwrap_or_else(|| *track.iter().max_by_key(|p| (area(p), std::cmp::Reverse(p.fno))).unwrap());
        let k = out.len();
        out.push(Query {
            query_set: (k + 1).to_string(),
            dataset_uid: format!("val_{k:010}"),
            object: b.id,
            title: b.title.clone(),
            query_frame: q,
            track,
            predicted,
            visual_crop: crop,
        });
    }
    out
}

/// Rz(−90°) · annotation = world; this is the inverse: world → annotation.
pub fn annotation_from_world(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(-p.y, p.x, p.z)
}

pub fn world_from_annotation(p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(p.y, -p.x, p.z)
}

fn xyz(v: &Vector3<f64>) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

/// The two annotations of an object: annotation 1 is the exact box, annotation 2 a second
/// annotator's slightly different box. Returns (JSON, annotation-frame centre) pairs.
fn annotations_for(b: &SceneBox, rng: &mut Rng) -> [(Value, Vector3<f64>); 2] {
    let centre = annotation_from_world(&Vector3::from(b.center));
    let dims = Vector3::new(2.0 * b.half_size[0], 2.0 * b.half_size[1], 2.0 * b.half_size[2]);
    // World orientation Rz(yaw) = Rz(−90°)·Rz(rz)  ⇒  rz = yaw + 90°.
    let rz = wrap_pi(b.yaw + std::f64::consts::FRAC_PI_2);
    let a1 = json!({"position": xyz(&centre), "rotation": xyz(&Vector3::new(0.0, 0.0, rz)), "dimension": xyz(&dims)});
    let c2 = centre + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.012;
    let d2 = dims.map(|d| d * (1.0 + 0.06 * rng.normal()).clamp(0.7, 1.3));
    let rz2 = wrap_pi(rz + 0.04 * rng.normal());
    let a2 = json!({"position": xyz(&c2), "rotation": xyz(&Vector3::new(0.0, 0.0, rz2)), "dimension": xyz(&d2)});
    [(a1, centre), (a2, c2)]
}

fn v3(v: &Vector3<f64>) -> Value {
    json!([v.x, v.y, v.z])
}

/// Identifiers of the clip.
pub struct Ids {
    pub video_uid: String,
    pub clip_uid: String,
    pub scan_uid: String,
}

/// The VQ3D annotation file (Ego4D's `vq3d_val.json` layout, with the prepared keys).
pub fn annotations_json(seed: u64, ids: &Ids, scene: &Scene, poses: &[Rigid3], queries: &[Query]) -> Value {
    let mut rng = Rng::stream(seed, "annotations");
    let mut sets = serde_json::Map::new();
    for q in queries {
        let b = &scene.boxes[q.object as usize - 1];
        let anns = annotations_for(b, &mut rng);
        let pose = &poses[q.query_frame];
        let mut s = serde_json::Map::new();
        s.insert("object_title".into(), json!(q.title));
        s.insert("3d_annotation_1".into(), anns[0].0.clone());
        s.insert("3d_annotation_2".into(), anns[1].0.clone());
        s.insert("query_frame".into(), json!(q.query_frame));
        s.insert("dataset_uid".into(), json!(q.dataset_uid));
        for (k, (_, c)) in anns.iter().enumerate() {
            let w = world_from_annotation(c);
            let in_q = pose.transform_point(&w);
            s.insert(format!("gt_3d_vec_world_{}", k + 1), v3(c));
            s.insert(format!("mp_gt_3d_vec_world_{}", k + 1), v3(&w));
            s.insert(format!("gt_3d_vec_{}", k + 1), v3(&in_q));
            s.insert(format!("mp_gt_3d_vec_{k}"), v3(&in_q));
        }
        sets.insert(q.query_set.clone(), Value::Object(s));
    }
    json!({
        "version": "1",
        "date": "synthetic",
        "description": "VQ3D annotations (synthetic clip)",
        "manifest": "",
        "videos": [{
            "video_uid": ids.video_uid,
            "split": "val",
            "scan_uid": ids.scan_uid,
            "clips": [{
                "clip_uid": ids.clip_uid,
                "annotations": [{"query_sets": Value::Object(sets)}],
            }],
        }],
    })
}

fn vq2d_box(p: &PixelBox, cam: &Intrinsics) -> Value {
    json!({
        "frame_number": p.fno,
        "x": p.x1 as f64,
        "y": p.y1 as f64,
        "width": (p.x2 - p.x1) as f64,
        "height": (p.y2 - p.y1) as f64,
        "rotation": 0,
        "original_width": cam.width,
        "original_height": cam.height,
        "video_frame_number": p.fno,
    })
}

fn pred_box(p: &PixelBox) -> Value {
    json!({"fno": p.fno, "x1": p.x1, "x2": p.x2, "y1": p.y1, "y2": p.y2})
}

/// VQ2D files: the queries (`vq_val.json` layout), the annotation list with dataset uids
/// (`val_annot.json` layout), and response-track predictions (VQ2D results layout).
pub fn vq2d_json(ids: &Ids, cam: &Intrinsics, frames: usize, fps: f64, queries: &[Query]) -> (Value, Value, Value) {
    let mut sets = serde_json::Map::new();
    let mut annot = Vec::new();
    for q in queries {
        let rt: Vec<Value> = q.track.iter().map(|p| vq2d_box(p, cam)).collect();
        sets.insert(
            q.query_set.clone(),
            json!({
                "is_valid": true,
                "errors": [],
                "warnings": [],
                "query_frame": q.query_frame,
                "query_video_frame": q.query_frame,
                "response_track": rt,
                "object_title": q.title,
                "visual_crop": vq2d_box(&q.visual_crop, cam),
            }),
        );
        annot.push(json!({
            "metadata": {"video_uid": ids.video_uid, "video_start_sec": 0.0,
                         "video_end_sec": frames as f64 / fps, "clip_fps": fps},
            "clip_uid": ids.clip_uid,
            "query_set": q.query_set,
            "query_frame": q.query_frame,
            "response_track": rt,
            "visual_crop": vq2d_box(&q.visual_crop, cam),
            "object_title": q.title,
            "dataset_uid": q.dataset_uid,
        }));
    }
    let vq = json!({
        "version": "1",
        "date": "synthetic",
        "description": "VQ2D queries (synthetic clip)",
        "manifest": "",
        "videos": [{
            "video_uid": ids.video_uid,
            "split": "val",
            "clips": [{
                "clip_uid": ids.clip_uid,
                "video_start_sec": 0.0,
                "video_end_sec": frames as f64 / fps,
                "video_start_frame": 0,
                "video_end_frame": frames,
                "clip_start_sec": 0.0,
                "clip_end_sec": frames as f64 / fps,
                "clip_start_frame": 0,
                "clip_end_frame": frames,
                "clip_fps": fps,
                "annotation_complete": true,
                "source_clip_uid": ids.clip_uid,
                "annotations": [{"query_sets": Value::Object(sets), "warnings": []}],
            }],
        }],
    });
    let tracks = json!({
        "version": "1.0",
        "challenge": "ego4d_vq2d_challenge",
        "dataset_uids": queries.iter().map(|q| q.dataset_uid.clone()).collect::<Vec<_>>(),
        "predicted_response_track": queries.iter().map(|q| json!([{
            "bboxes": q.predicted.iter().map(pred_box).collect::<Vec<_>>(),
            "score": 1.0,
        }])).collect::<Vec<_>>(),
        "ground_truth_response_track": queries.iter().map(|q| json!({
            "bboxes": q.track.iter().map(pred_box).collect::<Vec<_>>(),
            "score": 1.0,
        })).collect::<Vec<_>>(),
    });
    (vq, Value::Array(annot), tracks)
}

/// Ego4D's `scan_to_intrinsics` layout: `{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}`
/// (plus `model`; a PINHOLE camera has k1 = k2 = 0 and `model: "PINHOLE"`).
pub fn intrinsics_json(scan_uid: &str, cam: &Intrinsics) -> Value {
    let key = format!("('{}', '{}')", cam.width, cam.height);
    let p = &cam.params;
    let entry = match cam.model {
        super::camera::SynthCameraModel::Pinhole => {
            json!({"f": p[0], "cx": p[2], "cy": p[3], "k1": 0.0, "k2": 0.0, "model": "PINHOLE"})
        }
        super::camera::SynthCameraModel::RadialFisheye => {
            json!({"f": p[0], "cx": p[1], "cy": p[2], "k1": p[3], "k2": p[4], "model": "RADIAL_FISHEYE"})
        }
    };
    json!({ scan_uid: { key: entry } })
}
