//! The engines `reconstruct` can run its stages with: the COLMAP command-line binary (3.8 on
//! Debian 12: the method's COLMAP) or COLMAP 4.x through its official Python package, pycolmap
//! ([`pycolmap`]); `auto`, the default, takes pycolmap where its interpreter imports pycolmap
//! 4.x and the run needs nothing only the binary has. Both write the same workspace (database,
//! `sparse/0..n`, logs, manifest, report) through the same orchestrator; what differs is who
//! runs an operation and what its options are called ([`backend::Backend`],
//! [`crate::colmap::options_version`]). This module imports nothing from the pipeline.

pub mod backend;
pub mod pycolmap;

pub use backend::{Backend, Caps, Need, Op};

use serde::{Deserialize, Serialize};

/// Which program runs the COLMAP stages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Engine {
    /// pycolmap when its interpreter imports pycolmap >= 4.0 and the run needs nothing only
    /// the binary has (loop pairs, exact matching, a FLANN vocabulary tree); else the binary.
    #[default]
    Auto,
    /// The `colmap` binary (`--colmap PATH`).
    Colmap,
    /// pycolmap 4.x in a Python environment (`--pycolmap-python PATH`, `VQ3D_PYCOLMAP_PYTHON`).
    Pycolmap,
}

impl Engine {
    pub fn name(self) -> &'static str {
        match self {
            Engine::Auto => "auto",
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
