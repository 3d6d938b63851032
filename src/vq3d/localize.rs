//! Answering VQ3D queries: the 3D position of the query object from the response track's boxes,
//! the camera poses and a depth per box.
//!
//! For a track frame with pose `cam_from_world`, box centre `(u, v)` and depth `d` (along the
//! optical axis): `X_world = world_from_cam · (d · ray(u, v))`, `ray` being the camera model's
//! unprojection scaled to z = 1 (fisheye included). The depth comes from
//! - `map`: the median of the depth map inside the box (Ego4D's baseline, the method's choice);
//! - `sfm`: the median camera depth of the COLMAP 3D points observed inside the box, from a
//!   registered model (so already in metres in the world frame);
//! - `triangulate`: no depth at all, the least-squares intersection of the rays through the box
//!   centres of every usable track frame.
//!
//! Usable track frames are those with a frame number inside the pose table, a box inside the
//! image (Ego4D's test) and a pose (passing the quality filter unless told otherwise). `last`
//! answers from the latest of them (the benchmark default); `mean`, `median`, `weighted` (by
//! detection score) aggregate the per-frame answers of all of them. The query frame may use a
//! pose `register --fill-gaps` interpolated; track frames use real poses when any has one, and
//! the interpolated ones only when none has (`track_pose_interpolated`). [`Options::use_interpolated`]
//! off: real poses only.
//!
//! A query without a full answer (a world answer *and* a query-frame pose) records why in
//! `localize_reasons` ([`Unanswered::code`], [`QueryUnposed::code`]), which `evaluate
//! --per-clip` sums.

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Serialize;

pub use super::reasons::{QueryUnposed, query_pose};

use super::depth::{DepthError, DepthStore};
use super::tracks::{Track, TrackBox};
use crate::colmap::model::{Camera, Reconstruction};
use crate::geometry::Rigid3;
use crate::geometry::robust::median_in_place as median;
use crate::poses::PoseTable;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum FrameChoice {
    Last,
    Mean,
    Median,
    Weighted,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum DepthSource {
    Map,
    Sfm,
    Triangulate,
}

impl DepthSource {
    pub fn name(self) -> &'static str {
        match self {
            DepthSource::Map => "map",
            DepthSource::Sfm => "sfm",
            DepthSource::Triangulate => "triangulate",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Options {
    pub frame: FrameChoice,
    pub depth_source: DepthSource,
    /// Only poses that passed the producer's filter (Ego4D's `good_pose_reprojection`).
    pub good_only: bool,
    /// Triangulation needs two rays at least this far apart (degrees).
    pub min_ray_angle_deg: f64,
    /// Interpolated poses (`register --fill-gaps`) for query frames, and for track frames
    /// when no track frame has a real pose.
    pub use_interpolated: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            frame: FrameChoice::Last,
            depth_source: DepthSource::Map,
            good_only: true,
            min_ray_angle_deg: 2.0,
            use_interpolated: true,
        }
    }
}

/// COLMAP observations per video frame, for the `sfm` depth source: the image's own pose in
/// the (registered) model and its 2D points with a 3D point.
#[derive(Clone, Debug, Default)]
pub struct SfmIndex {
    frames: std::collections::HashMap<usize, SfmFrame>,
}

/// One image of the model: its pose and its observations `(pixel, 3D point)`.
type SfmFrame = (Rigid3, Vec<(Vector2<f64>, Vector3<f64>)>);

impl SfmIndex {
    /// Indexes registered models; an image's video frame is the number in its name. A frame in
    /// several models keeps the one with more observations.
    pub fn new(models: &[Reconstruction]) -> Self {
        let mut frames = std::collections::HashMap::new();
        for rec in models {
            for img in rec.images.values() {
                let Some(f) = crate::poses::frame_index_from_name(&img.name) else { continue };
                let obs: Vec<(Vector2<f64>, Vector3<f64>)> = img
                    .points2d
                    .iter()
                    .filter_map(|p| p.point3d().and_then(|id| rec.points3d.get(&id)).map(|x| (p.xy, x.xyz)))
                    .collect();
                let better = frames.get(&f).is_none_or(|(_, o): &(Rigid3, Vec<_>)| o.len() < obs.len());
                if better {
                    frames.insert(f, (img.cam_from_world, obs));
                }
            }
        }
        SfmIndex { frames }
    }

    pub fn num_frames(&self) -> usize {
        self.frames.len()
    }

    /// Median camera depth of the 3D points observed inside the box in `frame`.
    pub fn box_depth(&self, frame: usize, b: &TrackBox) -> Option<(f64, usize)> {
        let (pose, obs) = self.frames.get(&frame)?;
        let mut z: Vec<f64> = obs
            .iter()
            .filter(|(xy, _)| xy.x >= b.x1 && xy.x <= b.x2 && xy.y >= b.y1 && xy.y <= b.y2)
            .map(|(_, x)| pose.transform_point(x).z)
            .filter(|z| *z > 0.0)
            .collect();
        let n = z.len();
        median(&mut z).map(|d| (d, n))
    }
}

/// What one clip provides.
pub struct ClipContext<'a> {
    pub poses: &'a PoseTable,
    pub camera: &'a Camera,
    pub depth: Option<&'a mut DepthStore>,
    pub sfm: Option<&'a SfmIndex>,
}

/// Why a query got no answer.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum Unanswered {
    NoTrack,
    EmptyTrack,
    NoPosedTrackFrame,
    NoDepth,
    NoSfmPoints,
    TooFewRays,
    DegenerateRays,
    BehindCamera,
    Unprojection,
    NoClipInputs(String),
}

impl std::fmt::Display for Unanswered {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unanswered::NoTrack => f.write_str("no response track for the query"),
            Unanswered::EmptyTrack => f.write_str("the response track is empty"),
            Unanswered::NoPosedTrackFrame => f.write_str("no track frame with a pose and a box inside the image"),
            Unanswered::NoDepth => f.write_str("no depth inside the box of the chosen frame(s)"),
            Unanswered::NoSfmPoints => f.write_str("no COLMAP 3D point observed inside the box"),
            Unanswered::TooFewRays => f.write_str("fewer than two posed track frames to triangulate"),
            Unanswered::DegenerateRays => f.write_str("the track rays are nearly parallel"),
            Unanswered::BehindCamera => f.write_str("the triangulated point is behind the cameras"),
            Unanswered::Unprojection => f.write_str("the camera model cannot unproject the box centre"),
            Unanswered::NoClipInputs(why) => write!(f, "clip inputs missing: {why}"),
        }
    }
}

/// One answer, in the world frame of the poses.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    pub world: Vector3<f64>,
    /// The answer in the query frame's camera coordinates, when the query frame has a pose.
    pub query_cam: Option<Vector3<f64>>,
    pub query_pose: Option<Rigid3>,
    pub source: DepthSource,
    /// The track frames the answer used.
    pub frames: Vec<usize>,
    /// For `last` (and the first frame otherwise): the frame, its box and its depth.
    pub selected_frame: usize,
    pub selected_box: TrackBox,
    pub depth_m: Option<f64>,
    /// The track frames' poses are interpolated: no track frame had a real pose.
    pub track_pose_interpolated: bool,
}

struct Usable {
    frame: usize,
    b: TrackBox,
    cam_from_world: Rigid3,
}

/// The track frames with a box inside the image and a pose: real poses only (`interpolated`
/// false), or interpolated poses only.
fn usable_frames(ctx: &ClipContext, opts: &Options, track: &Track, interpolated: bool) -> Vec<Usable> {
    let (w, h) = (ctx.camera.width as f64, ctx.camera.height as f64);
    track
        .bboxes
        .iter()
        .filter(|b| b.fno >= 0 && (b.fno as usize) < ctx.poses.len() && b.inside(w, h))
        .filter(|b| ctx.poses.is_interpolated(b.fno as usize) == interpolated)
        .filter_map(|b| {
            ctx.poses.pose(b.fno as usize, opts.good_only).map(|p| Usable {
                frame: b.fno as usize,
                b: *b,
                cam_from_world: *p,
            })
        })
        .collect()
}

fn ray_cam(camera: &Camera, b: &TrackBox) -> Option<Vector3<f64>> {
    let (u, v) = b.center();
    camera.unproject(&Vector2::new(u, v))
}

/// The depth of one usable frame from the map or the SfM points.
fn frame_depth(ctx: &mut ClipContext, src: DepthSource, u: &Usable) -> Result<Result<f64, Unanswered>, DepthError> {
    match src {
        DepthSource::Map => {
            let (w, h) = (ctx.camera.width as usize, ctx.camera.height as usize);
            let Some(store) = ctx.depth.as_deref_mut() else {
                return Ok(Err(Unanswered::NoClipInputs("no depth maps".into())));
            };
            Ok(match store.get(u.frame, w, h)? {
                Some(m) => m.box_median(u.b.x1, u.b.x2, u.b.y1, u.b.y2).ok_or(Unanswered::NoDepth),
                None => Err(Unanswered::NoDepth),
            })
        }
        DepthSource::Sfm => Ok(match ctx.sfm {
            Some(s) => s.box_depth(u.frame, &u.b).map(|(d, _)| d).ok_or(Unanswered::NoSfmPoints),
            None => Err(Unanswered::NoClipInputs("no COLMAP model for --depth-source sfm".into())),
        }),
        DepthSource::Triangulate => unreachable!("triangulation takes no depth"),
    }
}

fn aggregate(points: &[(Vector3<f64>, f64)], how: FrameChoice) -> Vector3<f64> {
    match how {
        FrameChoice::Last => points[0].0,
        FrameChoice::Mean => {
            let s: Vec<[f64; 3]> = points.iter().map(|(p, _)| [p.x, p.y, p.z]).collect();
            let col = |i: usize| super::metrics::numpy_mean(&s.iter().map(|p| p[i]).collect::<Vec<_>>());
            Vector3::new(col(0), col(1), col(2))
        }
        FrameChoice::Median => {
            let col = |i: usize| median(&mut points.iter().map(|(p, _)| p[i]).collect::<Vec<_>>()).unwrap_or(f64::NAN);
            Vector3::new(col(0), col(1), col(2))
        }
        FrameChoice::Weighted => {
            let sw: f64 = points.iter().map(|(_, w)| w).sum();
            if sw > 0.0 {
                points.iter().map(|(p, w)| p * *w).sum::<Vector3<f64>>() / sw
            } else {
                points.iter().map(|(p, _)| p).sum::<Vector3<f64>>() / points.len() as f64
            }
        }
    }
}

/// Least-squares intersection of rays `(origin, unit direction, weight)`.
pub fn triangulate_rays(
    rays: &[(Vector3<f64>, Vector3<f64>, f64)],
    min_angle_deg: f64,
) -> Result<Vector3<f64>, Unanswered> {
    if rays.len() < 2 {
        return Err(Unanswered::TooFewRays);
    }
    let cos_min = min_angle_deg.to_radians().cos();
    let spread = rays.iter().enumerate().any(|(i, a)| rays[i + 1..].iter().any(|b| a.1.dot(&b.1) < cos_min));
    if !spread {
        return Err(Unanswered::DegenerateRays);
    }
    let mut a = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for (c, d, w) in rays {
        let m = (Matrix3::identity() - d * d.transpose()) * *w;
        a += m;
        rhs += m * c;
    }
    let x = a.lu().solve(&rhs).ok_or(Unanswered::DegenerateRays)?;
    let in_front = rays.iter().filter(|(c, d, _)| (x - c).dot(d) > 0.0).count();
    if in_front * 2 <= rays.len() {
        return Err(Unanswered::BehindCamera);
    }
    Ok(x)
}

/// Answers one query of a clip. `Ok(Err(reason))` when it cannot be answered; `Err` only for
/// unreadable depth files.
pub fn localize_query(
    ctx: &mut ClipContext,
    opts: &Options,
    query_frame: Option<i64>,
    track: Option<&Track>,
) -> Result<Result<Prediction, Unanswered>, DepthError> {
    let Some(track) = track else { return Ok(Err(Unanswered::NoTrack)) };
    if track.bboxes.is_empty() {
        return Ok(Err(Unanswered::EmptyTrack));
    }
    // Real poses answer when any track frame has one; a track whose frames are all in gaps
    // answers from the interpolated ones (unless told not to use them).
    let mut usable = usable_frames(ctx, opts, track, false);
    let track_pose_interpolated = usable.is_empty() && opts.use_interpolated;
    if track_pose_interpolated {
        usable = usable_frames(ctx, opts, track, true);
    }
    if usable.is_empty() {
        return Ok(Err(Unanswered::NoPosedTrackFrame));
    }
    // The latest usable frame (the first of equal frame numbers, as numpy's argmax).
    let mut last = 0;
    for (i, u) in usable.iter().enumerate() {
        if u.frame > usable[last].frame {
            last = i;
        }
    }
    let (world, frames, sel, depth_m) = if opts.depth_source == DepthSource::Triangulate {
        let mut rays = Vec::with_capacity(usable.len());
        for u in &usable {
            let Some(r) = ray_cam(ctx.camera, &u.b) else { return Ok(Err(Unanswered::Unprojection)) };
            let world_from_cam = u.cam_from_world.inverse();
            let d = world_from_cam.rotation * r.normalize();
            let w = if opts.frame == FrameChoice::Weighted { u.b.score.unwrap_or(1.0) } else { 1.0 };
            rays.push((u.cam_from_world.center(), d, w));
        }
        match triangulate_rays(&rays, opts.min_ray_angle_deg) {
            Ok(x) => (x, usable.iter().map(|u| u.frame).collect(), last, None),
            Err(e) => return Ok(Err(e)),
        }
    } else {
        let chosen: Vec<usize> = if opts.frame == FrameChoice::Last { vec![last] } else { (0..usable.len()).collect() };
        let mut points = Vec::with_capacity(chosen.len());
        let mut used = Vec::with_capacity(chosen.len());
        let mut first_depth = None;
        let mut why = Unanswered::NoDepth;
        for &i in &chosen {
            let u = &usable[i];
            let d = match frame_depth(ctx, opts.depth_source, u)? {
                Ok(d) => d,
                Err(e) => {
                    why = e;
                    continue;
                }
            };
            let Some(r) = ray_cam(ctx.camera, &u.b) else {
                why = Unanswered::Unprojection;
                continue;
            };
            let x = u.cam_from_world.inverse().transform_point(&(r * d));
            if first_depth.is_none() {
                first_depth = Some((i, d));
            }
            points.push((x, u.b.score.unwrap_or(1.0)));
            used.push(u.frame);
        }
        let Some((sel, d)) = first_depth else { return Ok(Err(why)) };
        (aggregate(&points, opts.frame), used, sel, Some(d))
    };
    let query_pose = query_pose(ctx.poses, query_frame, opts).ok();
    let query_cam = query_pose.as_ref().map(|p| p.transform_point(&world));
    Ok(Ok(Prediction {
        world,
        query_cam,
        query_pose,
        source: opts.depth_source,
        frames,
        selected_frame: usable[sel].frame,
        selected_box: usable[sel].b,
        depth_m,
        track_pose_interpolated,
    }))
}

// ---- whole annotation files ---------------------------------------------------------------

use std::collections::{BTreeMap, HashMap};

use serde_json::{Map, Value, json};

use super::annotations::{
    AnnotationFile, QueryKey, QuerySet, annotation_to_world, box3, vec3_value, world_to_annotation,
};
use super::tracks::{Predictions, Vq2dJoin};

#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    #[error(transparent)]
    Depth(#[from] DepthError),
    #[error("clip {clip}: {msg}")]
    Clip { clip: String, msg: String },
    #[error("{query}: {msg}")]
    Query { query: String, msg: String },
}

/// Everything one clip needs.
pub struct ClipData {
    pub poses: PoseTable,
    pub camera: Camera,
    pub depth: Option<DepthStore>,
    /// Shared between clips (one index can cover several clips' frames only if their frame
    /// numbers do not collide: pass one model per clip).
    pub sfm: Option<std::sync::Arc<SfmIndex>>,
}

/// Counts of a localization run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Summary {
    pub total: usize,
    pub answered: usize,
    pub with_query_pose: usize,
    /// Answered queries whose query-frame pose is interpolated.
    pub with_interpolated_query_pose: usize,
    /// Answered queries whose track frames' poses are interpolated (no real one).
    pub with_interpolated_track_pose: usize,
    /// Unanswered queries by reason.
    pub unanswered: BTreeMap<String, usize>,
    /// Queries without a full answer (world answer and query-frame pose) by reason code; a query
    /// can have two (its query frame's and its track's).
    pub reasons: BTreeMap<String, usize>,
    /// Answered queries by depth source.
    pub by_source: BTreeMap<String, usize>,
}

/// Every key `localize` writes into a query set (removed first, so that a results file
/// localized again holds only the new answer).
pub const PREDICTION_KEYS: [&str; 16] = [
    "pred_3d_vec_world",
    "mp_pred_3d_vec_world",
    "pred_3d_vec",
    "pred_3d_vec_query_frame",
    "mp_pred_3d_vec_query_frame",
    "rotated_pred_3d_vec_query_frame",
    "query_frame_pose",
    "pred_depth_source",
    "pred_frames",
    "selected_rt_frame",
    "selected_rt_bbox",
    "pred_depth_m",
    "localize_unanswered",
    "localize_reasons",
    "query_frame_pose_interpolated",
    "track_pose_interpolated",
];

fn matrix4_value(p: &Rigid3) -> Value {
    let m = p.to_matrix3x4();
    let mut rows: Vec<Vec<f64>> = (0..3).map(|r| (0..4).map(|c| m[(r, c)]).collect()).collect();
    rows.push(vec![0.0, 0.0, 0.0, 1.0]);
    json!(rows)
}

/// Fills the prepared ground-truth keys that are missing, as Ego4D's
/// `prepare_ground_truth_for_queries.py` and the authors' `run.py` write them:
/// `gt_3d_vec_world_w` (annotation frame), `mp_gt_3d_vec_world_w` (world frame), and with a
/// query-frame pose `gt_3d_vec_w` (query camera coordinates) and the authors' 0-based
/// `mp_gt_3d_vec_{w−1}` (same vector).
pub fn prepare_ground_truth(q: &mut QuerySet, query_pose: Option<&Rigid3>) {
    for w in [1u8, 2] {
        let Ok(b) = box3(q, w) else { return };
        let world = annotation_to_world(&b.center);
        q.entry(format!("gt_3d_vec_world_{w}")).or_insert_with(|| vec3_value(&b.center));
        q.entry(format!("mp_gt_3d_vec_world_{w}")).or_insert_with(|| vec3_value(&world));
        if let Some(p) = query_pose {
            let v = p.transform_point(&world);
            q.entry(format!("gt_3d_vec_{w}")).or_insert_with(|| vec3_value(&v));
            q.entry(format!("mp_gt_3d_vec_{}", w - 1)).or_insert_with(|| vec3_value(&v));
        }
    }
}

/// Writes one answer into its query set.
pub fn write_prediction(q: &mut QuerySet, p: &Prediction) {
    q.insert("mp_pred_3d_vec_world".into(), vec3_value(&p.world));
    q.insert("pred_3d_vec_world".into(), vec3_value(&world_to_annotation(&p.world)));
    q.insert("pred_depth_source".into(), json!(p.source.name()));
    q.insert("pred_frames".into(), json!(p.frames));
    q.insert("selected_rt_frame".into(), json!(p.selected_frame));
    let b = &p.selected_box;
    q.insert("selected_rt_bbox".into(), json!([b.x1, b.x2, b.y1, b.y2]));
    if let Some(d) = p.depth_m {
        q.insert("pred_depth_m".into(), json!(d));
    }
    match (&p.query_cam, &p.query_pose) {
        (Some(v), Some(pose)) => {
            q.insert("pred_3d_vec".into(), vec3_value(v));
            q.insert("mp_pred_3d_vec_query_frame".into(), vec3_value(v));
            q.insert("pred_3d_vec_query_frame".into(), vec3_value(&world_to_annotation(v)));
            q.insert("query_frame_pose".into(), matrix4_value(pose));
        }
        _ => {
            for k in ["pred_3d_vec_query_frame", "mp_pred_3d_vec_query_frame", "query_frame_pose"] {
                q.insert(k.into(), Value::Null);
            }
        }
    }
}

/// The query frame of a query set: its own `query_frame`, else the VQ2D query's.
pub fn query_frame_of(key: &QueryKey, q: &QuerySet, join: Option<&Vq2dJoin>) -> Option<i64> {
    q.get("query_frame")
        .and_then(Value::as_i64)
        .or_else(|| join.and_then(|j| j.by_query.get(key)).map(|j| j.query_frame))
}

/// The VQ2D `dataset_uid` of a query set: its own `dataset_uid`, else the join's.
pub fn dataset_uid_of(key: &QueryKey, q: &QuerySet, join: Option<&Vq2dJoin>) -> Option<String> {
    q.get("dataset_uid")
        .and_then(Value::as_str)
        .map(str::to_string)
        .or_else(|| join.and_then(|j| j.by_query.get(key)).and_then(|j| j.dataset_uid.clone()))
}

/// Localizes every query set of `file` in place. `clip_data(clip_uid, scan_uid)` provides each
/// clip's inputs once (`Ok(Err(why))` when the clip has none: its queries go unanswered).
pub fn localize_annotations(
    file: &mut AnnotationFile,
    tracks: &Predictions,
    join: Option<&Vq2dJoin>,
    opts: &Options,
    mut clip_data: impl FnMut(&str, Option<&str>) -> Result<Result<ClipData, String>, LocalizeError>,
) -> Result<Summary, LocalizeError> {
    let mut cache: HashMap<String, Result<ClipData, String>> = HashMap::new();
    let mut summary = Summary::default();
    file.for_each_query_mut(|key, scan, q| -> Result<(), LocalizeError> {
        summary.total += 1;
        for k in PREDICTION_KEYS {
            q.remove(k);
        }
        // The authors' evaluator reads `scan_uid` from every query set, as their result files
        // carry it there; Ego4D's files have it only on the video.
        if let Some(s) = scan
            && !q.contains_key("scan_uid")
        {
            q.insert("scan_uid".into(), json!(s));
        }
        if !cache.contains_key(&key.clip_uid) {
            let d = clip_data(&key.clip_uid, scan)?;
            cache.insert(key.clip_uid.clone(), d);
        }
        let data = cache.get_mut(&key.clip_uid).unwrap();
        let qf = query_frame_of(key, q, join);
        let mut reasons: Vec<&'static str> = Vec::new();
        let result = match data {
            Err(why) => Err(Unanswered::NoClipInputs(why.clone())),
            Ok(d) => {
                let track = dataset_uid_of(key, q, join).and_then(|u| tracks.by_uid.get(&u));
                let mut ctx =
                    ClipContext { poses: &d.poses, camera: &d.camera, depth: d.depth.as_mut(), sfm: d.sfm.as_deref() };
                let qpose = query_pose(ctx.poses, qf, opts);
                prepare_ground_truth(q, qpose.as_ref().ok());
                if let Err(why) = qpose {
                    reasons.push(why.code());
                }
                let interpolated = qpose.is_ok() && qf.is_some_and(|f| ctx.poses.is_interpolated(f as usize));
                localize_query(&mut ctx, opts, qf, track)?.map(|p| (p, interpolated))
            }
        };
        match result {
            Ok((p, interpolated)) => {
                summary.answered += 1;
                summary.with_query_pose += p.query_cam.is_some() as usize;
                if p.query_cam.is_some() && interpolated {
                    summary.with_interpolated_query_pose += 1;
                    q.insert("query_frame_pose_interpolated".into(), json!(true));
                }
                if p.track_pose_interpolated {
                    summary.with_interpolated_track_pose += 1;
                    q.insert("track_pose_interpolated".into(), json!(true));
                }
                *summary.by_source.entry(p.source.name().into()).or_default() += 1;
                write_prediction(q, &p);
            }
            Err(why) => {
                reasons.push(why.code());
                let reason = match &why {
                    Unanswered::NoClipInputs(_) => "clip inputs missing".to_string(),
                    w => w.to_string(),
                };
                *summary.unanswered.entry(reason).or_default() += 1;
                q.insert("localize_unanswered".into(), json!(why.to_string()));
            }
        }
        if !reasons.is_empty() {
            for r in &reasons {
                *summary.reasons.entry(r.to_string()).or_default() += 1;
            }
            q.insert("localize_reasons".into(), json!(reasons));
        }
        Ok(())
    })?;
    Ok(summary)
}

/// The test server's layout (Ego4D's `vq3d_test_unannotated_template.json` filled in, as the
/// authors' `reformat_vq3d_test_v2` writes it): per query set `pred_3d_vec_world` (the world
/// frame answer), `pred_3d_vec_query_frame` (query camera coordinates) and `query_frame_pose`
/// (4×4 cam_from_world), null when unknown.
pub fn submission(file: &AnnotationFile) -> Value {
    let mut top = file.extra.clone();
    top.insert("version".into(), json!("1.0"));
    top.insert("challenge".into(), json!("ego4d_vq3d_challenge"));
    let videos: Vec<Value> = file
        .videos
        .iter()
        .map(|v| {
            let mut vo = v.extra.clone();
            vo.insert("video_uid".into(), json!(v.video_uid));
            let clips: Vec<Value> = v
                .clips
                .iter()
                .map(|c| {
                    let anns: Vec<Value> = c
                        .annotations
                        .iter()
                        .map(|a| {
                            let Some(qs) = &a.query_sets else { return json!({}) };
                            let mut sets = Map::new();
                            for (id, q) in qs.iter() {
                                let g = |k: &str| q.get(k).cloned().unwrap_or(Value::Null);
                                sets.insert(
                                    id.clone(),
                                    json!({
                                        "pred_3d_vec_world": g("mp_pred_3d_vec_world"),
                                        "pred_3d_vec_query_frame": g("mp_pred_3d_vec_query_frame"),
                                        "query_frame_pose": g("query_frame_pose"),
                                    }),
                                );
                            }
                            let mut ao = Map::new();
                            ao.insert("query_sets".into(), Value::Object(sets));
                            if let Some(u) = a.extra.get("annotation_uid") {
                                ao.insert("annotation_uid".into(), u.clone());
                            }
                            Value::Object(ao)
                        })
                        .collect();
                    json!({"clip_uid": c.clip_uid, "annotations": anns})
                })
                .collect();
            vo.insert("clips".into(), json!(clips));
            Value::Object(vo)
        })
        .collect();
    top.insert("videos".into(), json!(videos));
    Value::Object(top)
}
