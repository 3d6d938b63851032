//! `reconstruct`: a video or a folder of frames → COLMAP sparse model(s) in a workspace.
//!
//! Options → plan → run → record: [`options`] holds the typed options and their validation,
//! [`plan`] turns them into each stage's command (pure, tested without COLMAP), `run` runs the
//! stages and `record` books them into the manifest and [`report`].
//!
//! Stages: `frames` (ffmpeg, only for a video), `feature_extractor`, `matcher`
//! (`sequential_matcher` or `exhaustive_matcher`), `mapper`. Before any stage runs, every COLMAP
//! option is checked against the installed binary. Each stage writes into a staging location
//! that is moved into place only when it succeeds, and is recorded in `WS/manifest.json` with a
//! fingerprint of its inputs and options, so that a rerun skips what is finished and an
//! interrupted stage leaves nothing half-written.
//!
//! Workspace layout: `database.db`, `sparse/0..n/`, `images/` (video only), `image_list.txt`,
//! `frames.json`, `logs/<stage>.log`, `manifest.json`, `report.json`.

mod checks;
pub mod frames;
pub mod ground_truth;
pub mod manifest;
pub mod options;
pub mod plan;
pub mod pycolmap_plan;
mod record;
pub mod report;
mod run;
mod space_check;
pub mod stats;
mod steps;

use std::time::Instant;

use crate::colmap::runner::RunnerError;
pub use crate::pipeline::error::ReconstructError;
pub(crate) use crate::pipeline::error::ws_err;
pub use options::ReconstructOptions;
pub use report::{ReconstructReport, StageReport};
pub use stats::{DatabaseStats, ModelStats, SubModelStats};

pub const DATABASE: &str = "database.db";
pub const SPARSE: &str = "sparse";
pub const REPORT: &str = "report.json";
const STAGING: &str = ".staging";

/// Runs the reconstruction. Writes `WS/report.json` whether it succeeds or not.
pub async fn reconstruct(opts: &ReconstructOptions) -> Result<ReconstructReport, ReconstructError> {
    reconstruct_explained(opts).await.map_err(|f| f.error)
}

/// A failed reconstruction: the error, and (for a workspace that was ours) the cause that
/// `report.json` records, for the one line the CLI prints.
#[derive(Debug)]
pub struct Failed {
    pub error: ReconstructError,
    pub cause: Option<Box<crate::pipeline::failure::Failure>>,
}

/// [`reconstruct`], with the failure's cause.
pub async fn reconstruct_explained(opts: &ReconstructOptions) -> Result<ReconstructReport, Box<Failed>> {
    let start = Instant::now();
    let ws = plan::abs(&opts.workspace);
    let mut report = ReconstructReport { workspace: ws.clone(), profile: opts.profile.clone(), ..Default::default() };
    let mut lock = None;
    let result = run::run(opts, &ws, &mut report, start, &mut lock).await;
    let failed = |error, cause| Box::new(Failed { error, cause });
    if lock.is_none() && !(opts.caller_holds_lock && ws.is_dir()) {
        // Refused before the workspace was ours (invalid options, or another run holds it):
        // its staging and report belong to someone else, or do not exist.
        return result.map(|()| report).map_err(|e| failed(e, None));
    }
    // Whatever an interrupted or failed stage left half-done goes.
    let _ = std::fs::remove_dir_all(ws.join(STAGING));
    report.total_wall_s = start.elapsed().as_secs_f64();
    match &result {
        Ok(()) => report.status = "ok".into(),
        Err(e) => {
            report.status = e.status().into();
            report.error = Some(e.to_string());
            if report.failed_stage.is_none()
                && let ReconstructError::Runner(
                    RunnerError::Cancelled { stage, .. } | RunnerError::Failed { stage, .. },
                ) = e
            {
                report.failed_stage = Some(stage.clone());
            }
            if !matches!(opts.chunk_step, options::ChunkStep::Window(_)) {
                crate::pipeline::failure::remove_unfinished_windows(&ws);
            }
            // A cause for a stage, or a known one (a full disk while setting up); an invalid
            // option before any stage keeps its own message.
            let cause = crate::pipeline::failure::classify(e, report.failed_stage.as_deref(), &ws);
            let known = report.failed_stage.is_some() || cause.kind != crate::pipeline::failure::CauseKind::Error;
            report.cause = known.then_some(cause);
        }
    }
    // The reserve's blocks are for this write (see `space`).
    crate::pipeline::space::release(&ws);
    let path = ws.join(REPORT);
    let written = crate::io_util::write_json_atomic(&path, &report);
    drop(lock);
    match (result, written) {
        (Ok(()), Ok(())) => Ok(report),
        (Ok(()), Err(source)) => Err(failed(ReconstructError::Workspace { path, source }, None)),
        (Err(e), w) => {
            if let Err(w) = w {
                tracing::error!("could not write {}: {w}", path.display());
            }
            Err(failed(e, report.cause.map(Box::new)))
        }
    }
}
