//! The error every pipeline step returns (`reconstruct`'s stages, chunked mapping's windows,
//! merges and adjustments), so that neither imports the other for it; the CLI turns it into
//! one line and an exit code, and `failure` into the cause `report.json` records.

use std::path::{Path, PathBuf};

use crate::colmap::profile::ProfileError;
use crate::colmap::runner::RunnerError;
use crate::process::CancelReason;

#[derive(Debug, thiserror::Error)]
pub enum ReconstructError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Profile(#[from] ProfileError),
    #[error(transparent)]
    Runner(#[from] RunnerError),
    #[error("{stage}: {message}")]
    Stage { stage: String, message: String },
    #[error("workspace {}: {source}", path.display())]
    Workspace { path: PathBuf, source: std::io::Error },
    /// Another run holds the workspace: nothing of it was touched.
    #[error(transparent)]
    Locked(crate::pipeline::lock::LockError),
    /// The space check refused to start (`--no-space-check` skips it).
    #[error(transparent)]
    Space(#[from] crate::pipeline::space::NotEnoughSpace),
}

impl ReconstructError {
    /// The exit code the CLI uses: 130 after Ctrl-C, 124 after a timeout, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            ReconstructError::Runner(RunnerError::Cancelled { reason: CancelReason::Interrupt, .. }) => 130,
            ReconstructError::Runner(RunnerError::Cancelled { reason: CancelReason::Timeout, .. }) => 124,
            _ => 1,
        }
    }

    pub(crate) fn status(&self) -> &'static str {
        match self.exit_code() {
            130 => "interrupted",
            124 => "timeout",
            _ => "failed",
        }
    }
}

pub(crate) fn ws_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReconstructError + '_ {
    move |source| ReconstructError::Workspace { path: path.to_path_buf(), source }
}
