//! `reconstruct --ground-truth PATH`: how far the reconstruction's camera centres are from known
//! ones (a synthetic clip's `gt/sparse/0`, or a poses file), after aligning each sub-model to the
//! ground truth by its own least-squares similarity (Umeyama, reconstruction → ground truth).
//! This is the reconstruct issue's accuracy figure: centre RMSE in the ground truth's units
//! (metres for `synth`), pooled over every matched frame of every sub-model, and its fraction of
//! the ground-truth path length.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::geometry::umeyama;
use crate::pipeline::frames::FrameMap;
use crate::poses::{PoseSource, ReadOptions, frame_index_from_name};

/// Ground-truth camera centres by frame index.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    pub path: PathBuf,
    pub centres: BTreeMap<usize, Vector3<f64>>,
}

impl GroundTruth {
    /// Any pose file [`PoseSource`] reads (docs/poses.md: a COLMAP model folder or a `sparse/`
    /// folder with one sub-model, our poses JSON, the Ego4D npy pair, the authors' JSON, a TUM
    /// trajectory, a `name X Y Z` centre list), in one world frame; every pose with a frame
    /// index counts (named poses take it from the digits in the name).
    pub fn read(path: &Path) -> Result<Self, String> {
        let source = PoseSource::read(path, &ReadOptions::default()).map_err(|e| e.to_string())?;
        source.one_world_frame().map_err(|e| e.to_string())?;
        let mut centres = BTreeMap::new();
        for r in &source.records {
            let f = r.frame.ok_or_else(|| {
                format!("{}: pose {:?} has no frame number", path.display(), r.name.as_deref().unwrap_or_default())
            })?;
            centres.insert(f, r.center);
        }
        if centres.len() < 3 {
            return Err(format!("{}: {} ground-truth pose(s); at least 3 are needed", path.display(), centres.len()));
        }
        Ok(Self { path: path.to_path_buf(), centres })
    }

    /// Sum of the distances between consecutive ground-truth centres (in frame order).
    pub fn path_length(&self) -> f64 {
        let c: Vec<&Vector3<f64>> = self.centres.values().collect();
        c.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// One sub-model against the ground truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSubModel {
    pub name: String,
    /// Registered frames with a ground-truth pose.
    pub matched: usize,
    /// Scale of the similarity ground truth ← sub-model (absent when not aligned).
    pub scale: Option<f64>,
    pub centre_rmse: Option<f64>,
    /// Why the sub-model was not aligned (fewer than 3 matched frames, collinear centres).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// `report.json`'s `ground_truth`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthStats {
    pub path: PathBuf,
    /// Always `sim3 per sub-model` (each sub-model has its own gauge).
    pub alignment: String,
    /// Frames (over all aligned sub-models) whose centre error is counted.
    pub matched: usize,
    /// Registered frames without a ground-truth pose.
    pub unmatched: usize,
    /// √(mean squared centre error) over every matched frame of every aligned sub-model, in
    /// the ground truth's units.
    pub centre_rmse: Option<f64>,
    pub centre_mean: Option<f64>,
    pub centre_max: Option<f64>,
    /// Length of the ground-truth path (consecutive centres in frame order).
    pub path_length: f64,
    /// `centre_rmse / path_length`.
    pub centre_rmse_fraction_of_path: Option<f64>,
    pub sub_models: Vec<GroundTruthSubModel>,
}

/// Aligns every sub-model in `sparse` to `gt`. Frames are matched by the clip frame that
/// `frames` gives each image file (else the frame number in the image's name).
pub fn compare_to_ground_truth(sparse: &Path, frames: &FrameMap, gt: &GroundTruth) -> Result<GroundTruthStats, String> {
    let models = crate::colmap::model::read_sparse(sparse).map_err(|e| format!("{}: {e}", sparse.display()))?;
    let by_file: BTreeMap<&str, usize> =
        frames.frames.iter().map(|f| (f.file.as_str(), f.clip_frame as usize)).collect();
    let mut errors = Vec::new();
    let mut unmatched = 0;
    let mut subs = Vec::new();
    for (name, rec) in &models {
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        let mut images: Vec<_> = rec.images.values().collect();
        images.sort_by(|a, b| a.name.cmp(&b.name));
        for im in images {
            let f = by_file.get(im.name.as_str()).copied().or_else(|| frame_index_from_name(&im.name));
            match f.and_then(|f| gt.centres.get(&f)) {
                Some(c) => {
                    src.push(im.cam_from_world.center());
                    dst.push(*c);
                }
                None => unmatched += 1,
            }
        }
        let mut sub = GroundTruthSubModel { name: name.clone(), matched: src.len(), ..Default::default() };
        if src.len() < 3 {
            sub.reason = Some(format!("only {} frame(s) with a ground-truth pose; 3 are needed", src.len()));
        } else {
            match umeyama(&src, &dst, true) {
                None => sub.reason = Some("degenerate: the matched centres are collinear".into()),
                Some(sim) => {
                    let e: Vec<f64> = src.iter().zip(&dst).map(|(s, d)| (sim.transform_point(s) - d).norm()).collect();
                    sub.scale = Some(sim.scale);
                    sub.centre_rmse = Some((e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt());
                    errors.extend(e);
                }
            }
        }
        subs.push(sub);
    }
    let n = errors.len();
    let rmse = (n > 0).then(|| (errors.iter().map(|x| x * x).sum::<f64>() / n as f64).sqrt());
    let path_length = gt.path_length();
    Ok(GroundTruthStats {
        path: gt.path.clone(),
        alignment: "sim3 per sub-model".into(),
        matched: n,
        unmatched,
        centre_rmse: rmse,
        centre_mean: (n > 0).then(|| errors.iter().sum::<f64>() / n as f64),
        centre_max: errors.iter().copied().reduce(f64::max),
        path_length,
        centre_rmse_fraction_of_path: rmse.filter(|_| path_length > 0.0).map(|r| r / path_length),
        sub_models: subs,
    })
}
