//! Run → record: how a finished or reused stage enters `WS/manifest.json` (saved at once, so a
//! killed run resumes after the last finished stage) and the report.

use std::path::{Path, PathBuf};

use super::manifest::{self, Manifest, StageRecord};
use super::report::{ReconstructReport, StageReport};
use super::{ReconstructError, ws_err};

/// The stages in the order they run; invalidating one drops its successors too.
pub const STAGE_ORDER: [&str; 5] = ["frames", "feature_extractor", "matcher", "loop_pairs", "mapper"];

/// Index of a stage in [`STAGE_ORDER`].
pub fn stage_index(name: &str) -> usize {
    STAGE_ORDER.iter().position(|s| *s == name).unwrap_or(STAGE_ORDER.len() - 1)
}

/// A stage that just finished.
pub struct Finished {
    pub name: &'static str,
    pub command: String,
    pub command_line: String,
    pub fingerprint: String,
    pub wall_s: f64,
    pub exit_code: Option<i32>,
    pub log: PathBuf,
}

/// Records a finished stage in the manifest (saved at once) and the report.
pub fn record_finished(
    f: Finished,
    ws: &Path,
    report: &mut ReconstructReport,
    manifest: &mut Manifest,
) -> Result<(), ReconstructError> {
    report.failed_stage = None;
    let finished_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    manifest.stages.insert(
        f.name.to_string(),
        StageRecord {
            fingerprint: f.fingerprint.clone(),
            command_line: f.command_line.clone(),
            wall_s: f.wall_s,
            exit_code: f.exit_code,
            finished_at,
        },
    );
    manifest.save(ws).map_err(ws_err(&ws.join(manifest::MANIFEST)))?;
    tracing::info!("{}: finished in {:.1} s", f.name, f.wall_s);
    report.stages.push(StageReport {
        name: f.name.into(),
        command: f.command,
        command_line: f.command_line,
        reused: false,
        wall_s: f.wall_s,
        exit_code: f.exit_code,
        log: f.log,
        fingerprint: f.fingerprint,
    });
    Ok(())
}

/// Reports a stage the manifest shows finished with the same fingerprint.
pub fn push_reused(
    report: &mut ReconstructReport,
    manifest: &Manifest,
    name: &str,
    command: &str,
    logs: &Path,
    fingerprint: &str,
) {
    let rec = &manifest.stages[name];
    tracing::info!("{name}: reused (finished before with the same inputs and options)");
    report.stages.push(StageReport {
        name: name.into(),
        command: command.into(),
        command_line: rec.command_line.clone(),
        reused: true,
        wall_s: rec.wall_s,
        exit_code: rec.exit_code,
        log: logs.join(format!("{name}.log")),
        fingerprint: fingerprint.into(),
    });
}

/// Drops manifest records of stage `from` (an index into [`STAGE_ORDER`]) and later.
pub fn invalidate_from(manifest: &mut Manifest, ws: &Path, from: usize) -> Result<(), ReconstructError> {
    let before = manifest.stages.len();
    for name in &STAGE_ORDER[from..] {
        manifest.stages.remove(*name);
    }
    if manifest.stages.len() != before {
        manifest.save(ws).map_err(ws_err(&ws.join(manifest::MANIFEST)))?;
    }
    Ok(())
}
