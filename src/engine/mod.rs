//! The engines `reconstruct` can run its stages with: the COLMAP command-line binary (3.8 on
//! Debian 12; the default) or COLMAP 4.x through its official Python package, pycolmap
//! ([`pycolmap`]). Both write the same workspace (database, `sparse/0..n`, logs, manifest,
//! report) through the same orchestrator; what differs is who runs a stage and what its options
//! are called (see [`crate::colmap::options_version`]).

pub mod pycolmap;

use serde::{Deserialize, Serialize};

/// Which program runs the COLMAP stages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// The `colmap` binary (`--colmap PATH`).
    #[default]
    Colmap,
    /// pycolmap 4.x in a Python environment (`--pycolmap-python PATH`, `VQ3D_PYCOLMAP_PYTHON`).
    Pycolmap,
}

impl Engine {
    pub fn name(self) -> &'static str {
        match self {
            Engine::Colmap => "colmap",
            Engine::Pycolmap => "pycolmap",
        }
    }
}

impl std::fmt::Display for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
