//! The VQ2D side of a VQ3D query: response tracks predicted by a VQ2D method (Ego4D's
//! prediction layout `{dataset_uids: [...], predicted_response_track: [[{bboxes: [{fno, x1, x2,
//! y1, y2}], score}]]}`, also wrapped in `{"predictions": ...}` as the EgoLoc files are), and the
//! files that say which VQ2D query a VQ3D query set is:
//! - the VQ2D queries (`vq_val.json` layout: `videos → clips → annotations[] → query_sets`, each
//!   with `query_frame`, `object_title`, `visual_crop`, `response_track`),
//! - the VQ2D annotation list (`val_annot.json`: one record per `dataset_uid`),
//! - the mapping `{video_uid: {clip_uid: {vq3d_ai: {vq3d_qset_id: {ai, qset_id}}}}}` from a VQ3D
//!   query set to its VQ2D annotation index and query set.
//!
//! The join follows the method authors' parser: a VQ2D annotation record belongs to the VQ2D
//! query with the same video, clip, query set id, query frame, object title and visual-crop
//! frame; when two records match one query, the later one wins (as there), and it is counted.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::annotations::{AnnotationFile, QueryKey};

/// Reading an input file failed.
pub type TrackError = crate::io_util::FileError;

fn read_json(path: &Path) -> Result<Value, TrackError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrackError::Io { path: path.into(), source })?;
    serde_json::from_str(&text).map_err(|e| TrackError::Format { path: path.into(), msg: format!("not JSON: {e}") })
}

fn fmt_err(path: &Path, msg: impl Into<String>) -> TrackError {
    TrackError::Format { path: path.into(), msg: msg.into() }
}

/// One box of a response track, in pixels (COLMAP's convention: the image spans [0, W]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackBox {
    /// Frame number in the clip.
    pub fno: i64,
    pub x1: f64,
    pub x2: f64,
    pub y1: f64,
    pub y2: f64,
    /// Detection score when the producer gives one (`detection_score` or `score`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

impl TrackBox {
    pub fn center(&self) -> (f64, f64) {
        ((self.x1 + self.x2) / 2.0, (self.y1 + self.y2) / 2.0)
    }

    /// Ego4D's "box within the frame" test (`x1 < W−1, x2 > 1, y1 < H−1, y2 > 1`).
    pub fn inside(&self, width: f64, height: f64) -> bool {
        self.x1 < width - 1.0 && self.x2 > 1.0 && self.y1 < height - 1.0 && self.y2 > 1.0
    }
}

/// A predicted response track.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Track {
    pub bboxes: Vec<TrackBox>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

fn parse_box(v: &Value) -> Result<TrackBox, String> {
    let num = |k: &str| v.get(k).and_then(Value::as_f64).ok_or_else(|| format!("'{k}': expected a number"));
    let fno = v.get("fno").and_then(Value::as_f64).ok_or("'fno': expected a frame number")?;
    if fno.fract() != 0.0 {
        return Err(format!("'fno': {fno} is not a whole frame number"));
    }
    let score = v.get("detection_score").or_else(|| v.get("score")).and_then(Value::as_f64);
    Ok(TrackBox { fno: fno as i64, x1: num("x1")?, x2: num("x2")?, y1: num("y1")?, y2: num("y2")?, score })
}

fn parse_track(v: &Value) -> Result<Track, String> {
    // A list of candidate tracks: the first is the prediction (Ego4D's `pred[0]`).
    let t = match v {
        Value::Array(a) => match a.first() {
            Some(t) => t,
            None => return Ok(Track::default()),
        },
        t => t,
    };
    let boxes = t.get("bboxes").and_then(Value::as_array).ok_or("expected {bboxes: [...]}")?;
    let bboxes = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| parse_box(b).map_err(|e| format!("bboxes[{i}]: {e}")))
        .collect::<Result<_, _>>()?;
    Ok(Track { bboxes, score: t.get("score").and_then(Value::as_f64) })
}

/// Predicted tracks by VQ2D `dataset_uid`.
#[derive(Clone, Debug, Default)]
pub struct Predictions {
    pub by_uid: HashMap<String, Track>,
    /// The uids in file order.
    pub order: Vec<String>,
}

impl Predictions {
    pub fn read(path: &Path) -> Result<Self, TrackError> {
        let v = read_json(path)?;
        Self::from_value(&v).map_err(|m| fmt_err(path, m))
    }

    pub fn from_value(v: &Value) -> Result<Self, String> {
        let v = v.get("predictions").unwrap_or(v);
        let uids = v
            .get("dataset_uids")
            .and_then(Value::as_array)
            .ok_or("expected VQ2D predictions {dataset_uids: [...], predicted_response_track: [...]}")?;
        let mut tracks =
            v.get("predicted_response_track").and_then(Value::as_array).ok_or("no 'predicted_response_track' list")?;
        // The EgoLoc files wrap the whole list once more.
        if tracks.len() == 1
            && uids.len() != 1
            && let Some(inner) = tracks[0].as_array()
        {
            tracks = inner;
        }
        if tracks.len() != uids.len() {
            return Err(format!("{} dataset_uids but {} predicted_response_track entries", uids.len(), tracks.len()));
        }
        let mut out = Predictions::default();
        for (i, (u, t)) in uids.iter().zip(tracks).enumerate() {
            let uid = u.as_str().ok_or_else(|| format!("dataset_uids[{i}]: expected a string"))?.to_string();
            let track = parse_track(t).map_err(|e| format!("predicted_response_track[{i}] ({uid}): {e}"))?;
            out.order.push(uid.clone());
            out.by_uid.insert(uid, track);
        }
        Ok(out)
    }
}

/// What the VQ2D side says about one VQ3D query set.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Vq2dQuery {
    pub vq2d_ai: usize,
    pub vq2d_qset_id: String,
    pub query_frame: i64,
    pub object_title: Option<String>,
    pub is_valid: bool,
    pub dataset_uid: Option<String>,
    /// Number of VQ2D annotation records that matched (1 normally).
    pub matches: usize,
    /// The ground-truth response track of the VQ2D query, as boxes.
    #[serde(skip)]
    pub gt_track: Track,
}

/// Counts from joining VQ3D query sets to their VQ2D queries.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct JoinReport {
    pub vq3d_queries: usize,
    pub mapped: usize,
    pub found_vq2d_query: usize,
    pub valid_vq2d_query: usize,
    pub title_mismatches: usize,
    pub with_dataset_uid: usize,
    pub ambiguous_dataset_uid: usize,
    pub vq2d_annotation_records: usize,
    /// Query sets that did not join, with the reason.
    pub unjoined: Vec<(String, String)>,
}

/// The join of VQ3D query sets to VQ2D queries and `dataset_uid`s.
#[derive(Clone, Debug, Default)]
pub struct Vq2dJoin {
    pub by_query: HashMap<QueryKey, Vq2dQuery>,
    pub report: JoinReport,
}

fn gt_track(q: &Value) -> Track {
    let bboxes = q
        .get("response_track")
        .and_then(Value::as_array)
        .map(|rt| {
            rt.iter()
                .filter_map(|b| {
                    let n = |k: &str| b.get(k).and_then(Value::as_f64);
                    let (x, y, w, h) = (n("x")?, n("y")?, n("width")?, n("height")?);
                    Some(TrackBox {
                        fno: n("frame_number")? as i64,
                        x1: x.trunc(),
                        y1: y.trunc(),
                        x2: (x + w).trunc(),
                        y2: (y + h).trunc(),
                        score: None,
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    Track { bboxes, score: None }
}

impl Vq2dJoin {
    /// Joins `vq3d` to the VQ2D queries file, the VQ2D annotation list and the mapping file.
    pub fn build(
        vq3d: &AnnotationFile,
        vq2d_queries: &Path,
        vq2d_annot: Option<&Path>,
        mapping: &Path,
    ) -> Result<Self, TrackError> {
        let q2 = read_json(vq2d_queries)?;
        let map = read_json(mapping)?;
        let annot = vq2d_annot.map(read_json).transpose()?;
        // VQ2D queries by (video, clip, ai, qset).
        let mut queries: HashMap<(String, String, usize, String), &Value> = HashMap::new();
        let videos = q2
            .get("videos")
            .and_then(Value::as_array)
            .ok_or_else(|| fmt_err(vq2d_queries, "expected {videos: [...]}"))?;
        for v in videos {
            let vu = v.get("video_uid").and_then(Value::as_str).unwrap_or_default();
            for c in v.get("clips").and_then(Value::as_array).into_iter().flatten() {
                let cu = c.get("clip_uid").and_then(Value::as_str).unwrap_or_default();
                for (ai, a) in c.get("annotations").and_then(Value::as_array).into_iter().flatten().enumerate() {
                    for (qid, q) in a.get("query_sets").and_then(Value::as_object).into_iter().flatten() {
                        queries.insert((vu.into(), cu.into(), ai, qid.clone()), q);
                    }
                }
            }
        }
        // Annotation records by (video, clip, qset, query_frame).
        let mut records: HashMap<(String, String, String, i64), Vec<&Value>> = HashMap::new();
        let mut n_records = 0;
        if let (Some(a), Some(p)) = (&annot, vq2d_annot) {
            let list = a.as_array().ok_or_else(|| fmt_err(p, "expected a list of VQ2D annotation records"))?;
            n_records = list.len();
            for (i, r) in list.iter().enumerate() {
                let s = |k: &str| r.get(k).and_then(Value::as_str).map(str::to_string);
                let (Some(vu), Some(cu), Some(qs), Some(qf)) = (
                    r.get("metadata").and_then(|m| m.get("video_uid")).and_then(Value::as_str),
                    s("clip_uid"),
                    s("query_set"),
                    r.get("query_frame").and_then(Value::as_i64),
                ) else {
                    return Err(fmt_err(
                        p,
                        format!("record {i}: expected metadata.video_uid, clip_uid, query_set, query_frame"),
                    ));
                };
                records.entry((vu.into(), cu, qs, qf)).or_default().push(r);
            }
        }
        let mut out = Vq2dJoin::default();
        out.report.vq2d_annotation_records = n_records;
        for (key, q3) in vq3d.queries() {
            out.report.vq3d_queries += 1;
            let m = map
                .get(&key.video_uid)
                .and_then(|v| v.get(&key.clip_uid))
                .and_then(|c| c.get(key.ai.to_string()))
                .and_then(|a| a.get(&key.qset_id));
            let Some(m) = m else {
                out.report.unjoined.push((key.to_string(), "not in the mapping file".into()));
                continue;
            };
            let (Some(ai2), Some(qs2)) =
                (m.get("ai").and_then(Value::as_u64), m.get("qset_id").and_then(Value::as_str))
            else {
                return Err(fmt_err(mapping, format!("{key}: expected {{ai, qset_id}}, found {m}")));
            };
            out.report.mapped += 1;
            let Some(q2) = queries.get(&(key.video_uid.clone(), key.clip_uid.clone(), ai2 as usize, qs2.to_string()))
            else {
                out.report.unjoined.push((key.to_string(), format!("VQ2D annotation {ai2} query set {qs2} not found")));
                continue;
            };
            out.report.found_vq2d_query += 1;
            let is_valid = q2.get("is_valid").and_then(Value::as_bool).unwrap_or(true);
            out.report.valid_vq2d_query += is_valid as usize;
            let Some(query_frame) = q2.get("query_frame").and_then(Value::as_i64) else {
                out.report.unjoined.push((key.to_string(), "VQ2D query has no query_frame".into()));
                continue;
            };
            let title = q2.get("object_title").and_then(Value::as_str).map(str::to_string);
            let title3 = q3.get("object_title").and_then(Value::as_str);
            if title3.is_some() && title.as_deref() != title3 {
                out.report.title_mismatches += 1;
            }
            let crop_frame = q2.get("visual_crop").and_then(|c| c.get("frame_number"));
            let hits: Vec<&&Value> = records
                .get(&(key.video_uid.clone(), key.clip_uid.clone(), qs2.to_string(), query_frame))
                .into_iter()
                .flatten()
                .filter(|r| {
                    r.get("object_title").and_then(Value::as_str) == title.as_deref()
                        && (crop_frame.is_none()
                            || r.get("visual_crop").and_then(|c| c.get("frame_number")) == crop_frame)
                })
                .collect();
            let dataset_uid =
                hits.last().and_then(|r| r.get("dataset_uid")).and_then(Value::as_str).map(str::to_string);
            if dataset_uid.is_some() {
                out.report.with_dataset_uid += 1;
            }
            if hits.len() > 1 {
                out.report.ambiguous_dataset_uid += 1;
            }
            out.by_query.insert(
                key.clone(),
                Vq2dQuery {
                    vq2d_ai: ai2 as usize,
                    vq2d_qset_id: qs2.to_string(),
                    query_frame,
                    object_title: title,
                    is_valid,
                    dataset_uid,
                    matches: hits.len(),
                    gt_track: gt_track(q2),
                },
            );
        }
        Ok(out)
    }
}
