//! `WS/report.json`: what a reconstruction ran, how long each stage took, and what came out.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ground_truth;
use super::stats::{DatabaseStats, ModelStats};
use crate::colmap::profile::Matcher;
use crate::ego4d::intrinsics::FixedCamera;

/// One stage in `report.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    pub name: String,
    /// The program's subcommand (`feature_extractor`, …; `ffmpeg` for frames).
    pub command: String,
    pub command_line: String,
    /// True when the manifest showed the stage finished with the same fingerprint, so it did
    /// not run; `wall_s` and `exit_code` are then those of the run that produced it.
    pub reused: bool,
    pub wall_s: f64,
    pub exit_code: Option<i32>,
    pub log: PathBuf,
    pub fingerprint: String,
}

/// `WS/report.json`: what ran, how long it took, and what came out.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReconstructReport {
    /// `ok`, `failed`, `interrupted` or `timeout`.
    pub status: String,
    pub error: Option<String>,
    /// Stage that failed or was interrupted.
    pub failed_stage: Option<String>,
    /// Why it failed and what to do (a full disk, a killed child, a timeout, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<crate::pipeline::failure::Failure>,
    /// What the space check estimated the remaining stages need (absent when it was skipped
    /// or nothing was left to run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub space: Option<crate::pipeline::space::SpaceEstimate>,
    pub workspace: PathBuf,
    pub profile: String,
    pub profile_description: String,
    pub matcher: Option<Matcher>,
    /// `colmap` or `pycolmap` (absent in reports written before there were two engines).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub engine: String,
    /// Why that engine: `--engine colmap`, or what `auto` found (`auto: pycolmap 4.2.1 imports
    /// from …`, `auto: the colmap binary, because …`).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub engine_reason: String,
    /// The detected version: `COLMAP 3.8`, or `pycolmap 4.2.1`.
    pub colmap_version: String,
    pub colmap_banner: String,
    /// The `scan_to_intrinsics.json` given with `--intrinsics`, and the fixed RADIAL_FISHEYE
    /// camera taken from it for the frames' resolution.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics_file: Option<PathBuf>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixed_camera: Option<FixedCamera>,
    /// Options translated for the installed COLMAP version.
    pub option_notes: Vec<String>,
    /// What the stage checks found that did not stop the run (frames COLMAP could not read).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    pub num_frames: usize,
    pub stages: Vec<StageReport>,
    /// Wall time of this call.
    pub total_wall_s: f64,
    /// Sum of the wall times of the child processes that ran in this call.
    pub children_wall_s: f64,
    pub database: Option<DatabaseStats>,
    pub model: Option<ModelStats>,
    /// With `--loop-pairs K` (or the profile's `loop_pairs`): the candidates, which of them
    /// COLMAP verified, and their inliers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loop_pairs: Option<crate::loops::LoopPairsReport>,
    /// With `--retrieve K`: the frames the mapper left, matched and registered after it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retrieval: Option<crate::pipeline::retrieve::RetrievalReport>,
    /// Exact matching (`--exact-matching`): pairs, matches and seconds of the native step.
    #[serde(default)]
    pub exact_matching: Option<crate::matching::ExactReport>,
    /// With chunked mapping: the windows, the merge graph and the final bundle adjustments.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chunked: Option<crate::pipeline::chunked::stage::ChunkedReport>,
    /// With chunked mapping: how many windows the clip is cut into (what `--chunk-prepare`
    /// tells a cluster script to submit).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub chunk_windows: usize,
    /// With `--ground-truth`: camera-centre error after aligning each sub-model to it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ground_truth: Option<ground_truth::GroundTruthStats>,
}

pub(crate) use crate::io_util::is_zero;

impl ReconstructReport {
    pub fn read(path: &Path) -> Result<Self, String> {
        let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_slice(&b).map_err(|e| format!("{}: not a reconstruct report: {e}", path.display()))
    }
}
