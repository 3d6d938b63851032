//! `reconstruct --retrieve K`: after the mapper, the frames no sub-model holds are matched
//! against the registered frames that look most alike ([`crate::loops::retrieval`]), COLMAP
//! verifies those pairs, and each sub-model, largest first, takes what it can of the frames in
//! rounds of `image_registrator` (PnP against its points) and `point_triangulator` (new points
//! from the frames it took, so that the next round can place a frame that only sees those):
//! the rounds of chunked mapping's leftover step ([`super::chunked::leftovers`]), with the same
//! checks: a frame far off its neighbours or fitting the model's points much worse than the
//! model's own frames is removed again. No pose the mapper found moves.
//!
//! Why: a VQ3D query is answerable only when its query frame has a pose, and query frames are
//! often in a fast head turn or a blur, which the sequential matcher's pairs cannot place. On
//! the 140-frame `--fast-turns 4` test clip the rounds placed 6 of the 23 turn frames within
//! 2.2° and 16 cm of the truth, and 16 other frames the mapper had left.
//!
//! The pairs are matched into a copy of the clip's database (`.staging/retrieve.db`, removed
//! afterwards), so `database.db` stays the matcher's and a rerun with other settings starts from
//! the same data. The step runs inside the mapper stage, before its models are committed: its
//! settings are part of the mapper's fingerprint, and `WS/retrieval.json` (also `report.json`'s
//! `retrieval`) records what it did.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::chunked::ChunkOptions;
use super::chunked::leftovers::{self, LeftoverJob, LeftoverReport};
use super::chunked::stage::ChunkedStage;
use super::error::ReconstructError;
use crate::colmap::model;
use crate::colmap::profile::set_option;
use crate::colmap::runner::{self, ProgressKind, RunnerError};
use crate::engine::{Backend, Op};
use crate::loops::LoopOptions;
use crate::process::Cancel;

/// The copy of the clip's database the pairs are matched into, in the staging folder.
pub const RETRIEVE_DB: &str = "retrieve.db";
/// The pair list, in the staging folder.
pub const RETRIEVE_PAIRS: &str = "retrieve_pairs.txt";
/// What the step did, next to `report.json`.
pub const RETRIEVAL_JSON: &str = "retrieval.json";

/// The step in a plan.
#[derive(Clone, Debug, PartialEq)]
pub struct RetrievePlan {
    /// Candidates per frame (`top_k`) and the sequential window they stay outside of.
    pub options: LoopOptions,
    /// `matches_importer`'s option list, in the backend's names, reading [`RETRIEVE_PAIRS`]
    /// into [`RETRIEVE_DB`].
    pub import: Vec<(String, String)>,
    /// The mapper's options in COLMAP's CLI names: the rounds use its thresholds and image path.
    pub cli_mapper: Vec<(String, String)>,
}

/// `report.json`'s `retrieval` (also `WS/retrieval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RetrievalReport {
    pub top_k: usize,
    pub window: usize,
    /// Frames in no sub-model after the mapper.
    pub unposed: usize,
    /// Of those, frames with at least one candidate, and the candidate pairs.
    pub frames_with_candidates: usize,
    pub candidates: usize,
    /// Candidates with inlier matches after COLMAP's verification.
    pub verified: usize,
    pub inliers_total: usize,
    /// Frames now in a sub-model that were in none.
    pub registered: usize,
    /// Per sub-model, the rounds (`pass` is 1; the largest model's `registered` counts the
    /// other models' frames it took too).
    pub models: Vec<LeftoverReport>,
    pub finder_s: f64,
    pub matching_s: f64,
    pub wall_s: f64,
    /// Why the step ended early (the models keep what it had registered by then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Where the step runs and what with.
pub struct RetrieveRun<'a> {
    pub plan: &'a RetrievePlan,
    pub engine: &'a Backend,
    pub program: &'a Path,
    /// The mapper's staged `sparse/` (numbered models), extended in place.
    pub sparse: &'a Path,
    /// The clip's database (read only).
    pub db: &'a Path,
    pub staging: &'a Path,
    pub ws: &'a Path,
    pub logs: &'a Path,
    /// Frame file names in the clip's order.
    pub names: &'a [String],
    pub threads: usize,
    pub env: &'a [(String, String)],
}

fn stage_err(message: String) -> ReconstructError {
    ReconstructError::Stage { stage: "mapper".into(), message: format!("retrieval: {message}") }
}

/// Runs the step; a failed COLMAP command ends it with what it has (in `error`), cancelling
/// ends the run.
pub async fn run(r: RetrieveRun<'_>, cancel: &mut Cancel) -> Result<RetrievalReport, ReconstructError> {
    let t0 = Instant::now();
    let mut report =
        RetrievalReport { top_k: r.plan.options.top_k, window: r.plan.options.window, ..Default::default() };
    let mut models = read_models(r.sparse)?;
    let posed: HashSet<String> = models.iter().flat_map(|(_, m)| m.images.values().map(|im| im.name.clone())).collect();
    let unposed: HashSet<String> = r.names.iter().filter(|n| !posed.contains(*n)).cloned().collect();
    report.unposed = unposed.len();
    if unposed.is_empty() || models.is_empty() {
        report.wall_s = t0.elapsed().as_secs_f64();
        return Ok(report);
    }
    let db = r.staging.join(RETRIEVE_DB);
    let _ = crate::colmap::database::remove_database_files(&db);
    crate::colmap::database::checkpoint(r.db).map_err(|e| stage_err(e.to_string()))?;
    std::fs::copy(r.db, &db).map_err(|e| stage_err(format!("copying {} to {}: {e}", r.db.display(), db.display())))?;
    let found = crate::loops::retrieval::retrieval_pairs(&db, &r.plan.options, &unposed, &posed)
        .map_err(|e| stage_err(e.to_string()))?;
    report.frames_with_candidates = found.frames;
    report.candidates = found.num_candidates;
    report.finder_s = found.seconds;
    let result = if found.candidates.is_empty() { Ok(()) } else { match_pairs(&r, &found.candidates, cancel).await };
    match result {
        Ok(()) => {
            let verified = crate::loops::verification(&db, &found.candidates).map_err(|e| stage_err(e.to_string()))?;
            report.verified = verified.iter().filter(|v| v.inliers > 0).count();
            report.inliers_total = verified.iter().map(|v| v.inliers).sum();
            report.matching_s = t0.elapsed().as_secs_f64() - report.finder_s;
            register_rounds(&r, &db, &mut models, &unposed, &mut report, cancel).await?;
        }
        Err(RunStep::Cancelled(e)) => return Err(e),
        Err(RunStep::Failed(e)) => report.error = Some(e),
    }
    if let Err((p, e)) = crate::colmap::database::remove_database_files(&db) {
        tracing::warn!("retrieval: could not remove {}: {e}", p.display());
    }
    report.wall_s = t0.elapsed().as_secs_f64();
    tracing::info!(
        "retrieval: {} of {} unposed frame(s) registered; {} of {} candidate pair(s) verified; {:.1} s",
        report.registered,
        report.unposed,
        report.verified,
        report.candidates,
        report.wall_s
    );
    Ok(report)
}

enum RunStep {
    Cancelled(ReconstructError),
    Failed(String),
}

/// The numbered models of `sparse`, with their folders.
fn read_models(sparse: &Path) -> Result<Vec<(PathBuf, model::Reconstruction)>, ReconstructError> {
    let models = model::read_sparse(sparse).map_err(|e| stage_err(e.to_string()))?;
    Ok(models.into_iter().map(|(name, m)| (sparse.join(name), m)).collect())
}

/// Matches and verifies the candidates into the step's database.
async fn match_pairs(
    r: &RetrieveRun<'_>,
    candidates: &[crate::loops::Candidate],
    cancel: &mut Cancel,
) -> Result<(), RunStep> {
    let list = r.staging.join(RETRIEVE_PAIRS);
    crate::loops::write_pair_list(&list, candidates).map_err(|e| RunStep::Cancelled(stage_err(e.to_string())))?;
    let cmd = r
        .engine
        .stage_command("retrieve_pairs".into(), Op::ImportMatches, r.plan.import.clone(), ProgressKind::None, 0)
        .map_err(|e| RunStep::Cancelled(stage_err(e.to_string())))?;
    let log = r.logs.join("retrieve_pairs.log");
    tracing::info!(
        "retrieval: matching {} pair(s): {}",
        candidates.len(),
        crate::process::shell_join(&cmd.argv(r.program))
    );
    let bar = indicatif::ProgressBar::hidden();
    match runner::run_stage(r.program, &cmd, r.env, r.ws, &log, &bar, cancel).await {
        Ok(_) => Ok(()),
        Err(e @ RunnerError::Cancelled { .. }) => Err(RunStep::Cancelled(ReconstructError::Runner(e))),
        Err(e) => Err(RunStep::Failed(format!("{}: {e} (log {})", Op::ImportMatches.colmap_command(), log.display()))),
    }
}

/// Each model, largest first, takes what it can of the frames still in none.
async fn register_rounds(
    r: &RetrieveRun<'_>,
    db: &Path,
    models: &mut [(PathBuf, model::Reconstruction)],
    unposed: &HashSet<String>,
    report: &mut RetrievalReport,
    cancel: &mut Cancel,
) -> Result<(), ReconstructError> {
    let mut mapper_options = r.plan.cli_mapper.clone();
    set_option(&mut mapper_options, "database_path", db.display().to_string());
    let stage = ChunkedStage {
        program: r.program.to_path_buf(),
        mapper_options,
        ba_options: Vec::new(),
        names: r.names.to_vec(),
        mapper_fingerprint: String::new(),
        chunk: ChunkOptions::default(),
        threads: r.threads,
        ws: r.ws.to_path_buf(),
        env: r.env.to_vec(),
        camera: None,
        engine: r.engine.clone(),
        keyframes: Vec::new(),
    };
    let mut left: Vec<usize> = (0..r.names.len()).filter(|&f| unposed.contains(&r.names[f])).collect();
    let mut order: Vec<usize> = (0..models.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse(models[k].1.images.len()));
    for (rank, k) in order.into_iter().enumerate() {
        if left.is_empty() {
            break;
        }
        // The largest model is also offered the other models' frames: the points it
        // triangulates from them are what places many a turn frame in the next round (on the
        // test clip 2 turn frames of 23 without them, 6 with). The frames then in two models
        // keep the first model's pose in `register`. The others take only frames in none.
        let candidates: Vec<usize> = if rank == 0 {
            let own: HashSet<&str> = models[k].1.images.values().map(|im| im.name.as_str()).collect();
            (0..r.names.len()).filter(|&f| !own.contains(r.names[f].as_str())).collect()
        } else {
            left.clone()
        };
        let (src, m) = &mut models[k];
        let before = m.images.len();
        let job = LeftoverJob {
            model_index: k,
            pass: 1,
            model: std::mem::take(m),
            src: src.clone(),
            candidates,
            dir: r.staging.join("retrieve").join(k.to_string()),
            // A blurred frame fits the points worse than its sharp neighbours by nature (0.8 px
            // against 0.26 px on the test clip, where the poses were within 2° of the truth);
            // the continuity check still removes a frame far off its neighbours.
            judge_error: false,
        };
        let (extended, lr) = leftovers::register(&stage, job, r.threads, cancel.clone()).await?;
        if extended.images.len() > before {
            // Replace the staged model: the new files beside it, then swapped in.
            let tmp = r.staging.join("retrieve").join(format!("{k}.model"));
            let _ = std::fs::remove_dir_all(&tmp);
            model::write_model_bin(&extended, &tmp).map_err(|e| stage_err(e.to_string()))?;
            std::fs::remove_dir_all(&*src).map_err(|e| stage_err(format!("{}: {e}", src.display())))?;
            std::fs::rename(&tmp, &*src).map_err(|e| stage_err(format!("{}: {e}", src.display())))?;
            let now: HashSet<&str> = extended.images.values().map(|im| im.name.as_str()).collect();
            left.retain(|&f| !now.contains(r.names[f].as_str()));
        }
        if lr.error.is_some() && report.error.is_none() {
            report.error = lr.error.clone();
        }
        report.models.push(lr);
        *m = extended;
    }
    report.registered = unposed.len() - left.len();
    let _ = std::fs::remove_dir_all(r.staging.join("retrieve"));
    Ok(())
}
