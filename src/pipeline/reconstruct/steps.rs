//! Steps of one stage of `reconstruct` that are not the running itself: a finished stage
//! reused, a chunked run's cluster step (`--chunk-prepare`, `--chunk-merge`), the loop stage's
//! verified pairs recorded, and the checks after extraction and matching.

use super::checks;
use super::manifest::Manifest;
use super::options::{ChunkStep, ReconstructOptions};
use super::plan::{ChunkedPlan, Paths, Planned};
use super::record::push_reused;
use super::report::ReconstructReport;
use super::{ReconstructError, ws_err};
use crate::pipeline::chunked::stage::ChunkedReport;
use crate::pipeline::frames::FrameMap;
use crate::process::Cancel;

/// A stage finished with the same fingerprint: recorded as reused, with the reports it kept.
pub(super) fn reuse(p: &Planned, paths: &Paths, report: &mut ReconstructReport, manifest: &Manifest) {
    push_reused(report, manifest, p.name, &p.cmd.command, &paths.logs, &p.fingerprint);
    if p.name == "loop_pairs" {
        report.loop_pairs = std::fs::read(&paths.loop_report).ok().and_then(|b| serde_json::from_slice(&b).ok());
    }
    if p.name == "mapper" && p.retrieve.is_some() {
        let kept = retrieval_json(paths).1;
        report.retrieval = std::fs::read(kept).ok().and_then(|b| serde_json::from_slice(&b).ok());
    }
    if p.name == "matcher" && p.exact.is_some() {
        // Absent for a workspace matched before the file was kept: then nothing is known.
        report.exact_matching = std::fs::read(&paths.exact_report).ok().and_then(|b| serde_json::from_slice(&b).ok());
    }
}

/// The cluster steps of a chunked mapper stage: `--chunk-prepare` writes the cut and maps
/// window 0 (returns true: the run ends there); `--chunk-merge` refuses while windows are
/// missing.
pub(super) async fn chunk_step(
    opts: &ReconstructOptions,
    p: &Planned,
    c: &ChunkedPlan,
    paths: &Paths,
    frame_map: &FrameMap,
    cancel: &mut Cancel,
    report: &mut ReconstructReport,
) -> Result<bool, ReconstructError> {
    let mut stage = super::run::chunked_stage(opts, p, c, paths, frame_map)?;
    match opts.chunk_step {
        ChunkStep::Prepare => {
            let windows = stage.write_windows()?;
            // Window 0 gives the others its camera: it maps here, before the array.
            let w0 = crate::pipeline::chunked::stage::ensure_camera(&mut stage, cancel, false).await?;
            tracing::info!(
                "chunks: the database is ready; {} windows to map (--only-chunk 0..{}), then --chunk-merge",
                windows.len(),
                windows.len().saturating_sub(1)
            );
            report.chunked = Some(ChunkedReport {
                options: c.options.clone(),
                camera: stage.camera.clone(),
                windows: w0.into_iter().collect(),
                ..Default::default()
            });
            report.chunk_windows = windows.len();
            return Ok(true);
        }
        ChunkStep::Merge => {
            let missing = crate::pipeline::chunked::stage::missing_windows(&stage);
            if !missing.is_empty() {
                let list: Vec<String> = missing.iter().map(|w| w.index.to_string()).collect();
                return Err(ReconstructError::Input(format!(
                    "--chunk-merge: {} of {} windows are not mapped yet (windows {}); run `reconstruct … --only-chunk I` for each",
                    missing.len(),
                    stage.windows().len(),
                    list.join(", ")
                )));
            }
        }
        _ => {}
    }
    Ok(false)
}

/// The loop stage's candidates verified in the staged database, recorded; returns the
/// finder's seconds (part of the stage's wall).
pub(super) fn record_loops(
    p: &Planned,
    paths: &Paths,
    found: &crate::loops::LoopCandidates,
    report: &mut ReconstructReport,
) -> Result<f64, ReconstructError> {
    let stage_err = |message: String| ReconstructError::Stage { stage: p.name.into(), message };
    let verified =
        crate::loops::verification(&paths.stage_db, &found.candidates).map_err(|e| stage_err(e.to_string()))?;
    let r = crate::loops::LoopPairsReport::new(found, &verified);
    tracing::info!(
        "loop_pairs: {} of {} candidates verified ({} inliers); finder {:.1} s",
        r.verified,
        r.candidates,
        r.inliers_total,
        r.finder_s
    );
    let finder_s = r.finder_s;
    crate::io_util::write_json_atomic(&paths.stage_loop_report, &r).map_err(ws_err(&paths.stage_loop_report))?;
    report.loop_pairs = Some(r);
    Ok(finder_s)
}

/// The checks after a stage ran, before it is committed: extraction's (every frame has
/// features; undefined descriptor rows cleared) and matching's.
pub(super) fn after_run(
    p: &Planned,
    paths: &Paths,
    log: &std::path::Path,
    report: &mut ReconstructReport,
) -> Result<(), ReconstructError> {
    let stage_err = |message: String| ReconstructError::Stage { stage: p.name.into(), message };
    match p.name {
        "feature_extractor" => {
            let w = checks::after_features(&paths.stage_db, p.cmd.total_images as usize, log).map_err(stage_err)?;
            for w in &w {
                tracing::warn!("{w}");
            }
            report.warnings.extend(w);
            // Before anything matches them: see `clear_undefined_descriptors` for why.
            let n = crate::colmap::database::clear_undefined_descriptors(&paths.stage_db)
                .map_err(|e| stage_err(e.to_string()))?;
            if n > 0 {
                tracing::info!("feature_extractor: {n} descriptor row(s) of a flat patch (NaN) set to zero");
            }
        }
        "matcher" => checks::after_matching(&paths.stage_db).map_err(stage_err)?,
        _ => {}
    }
    Ok(())
}

/// `--retrieve`: the step after the mapper, on the staged models
/// ([`crate::pipeline::retrieve`]); its record is staged beside them. Returns its seconds.
pub(super) async fn retrieve(
    p: &Planned,
    opts: &ReconstructOptions,
    paths: &Paths,
    frame_map: &FrameMap,
    env: &[(String, String)],
    cancel: &mut Cancel,
    report: &mut ReconstructReport,
) -> Result<f64, ReconstructError> {
    let Some((plan, engine)) = &p.retrieve else { return Ok(0.0) };
    let names: Vec<String> = frame_map.frames.iter().map(|f| f.file.clone()).collect();
    let r = crate::pipeline::retrieve::RetrieveRun {
        plan,
        engine,
        program: &p.program,
        sparse: &paths.stage_sparse,
        db: &paths.db,
        staging: &paths.staging,
        ws: &paths.ws,
        logs: &paths.logs,
        names: &names,
        threads: opts.threads.unwrap_or_else(crate::process::cores),
        env,
    };
    let r = crate::pipeline::retrieve::run(r, cancel).await?;
    let seconds = r.wall_s;
    let json = retrieval_json(paths).0;
    crate::io_util::write_json_atomic(&json, &r).map_err(ws_err(&json))?;
    report.retrieval = Some(r);
    Ok(seconds)
}

/// The retrieval step's record in the staging folder and in the workspace.
fn retrieval_json(paths: &Paths) -> (std::path::PathBuf, std::path::PathBuf) {
    let name = crate::pipeline::retrieve::RETRIEVAL_JSON;
    (paths.staging.join(name), paths.ws.join(name))
}

/// With the mapper's models: the retrieval step's record goes with the models it extended;
/// without the step an older run's file would describe other models.
pub(super) fn commit_retrieval(paths: &Paths) -> Result<(), String> {
    let (staged, kept) = retrieval_json(paths);
    commit_record(&staged, &kept)
}

/// A stage's record committed with its output: the staged file moved to `kept`, or, when the
/// run staged none, an older `kept` removed.
pub(super) fn commit_record(staged: &std::path::Path, kept: &std::path::Path) -> Result<(), String> {
    let moved = if staged.is_file() {
        std::fs::rename(staged, kept)
    } else {
        std::fs::remove_file(kept).or_else(|e| match e.kind() {
            std::io::ErrorKind::NotFound => Ok(()),
            _ => Err(e),
        })
    };
    moved.map_err(|e| format!("{}: {e}", kept.display()))
}
