//! The pycolmap engine: `reconstruct --engine pycolmap` runs feature extraction, sequential or
//! exhaustive matching and the incremental or global mapper through COLMAP 4.x's Python
//! package, one stage per child process of [`crate::process`] (own process group, log,
//! progress from COLMAP's glog lines, cancellation, timeout), into the same workspace,
//! staging, manifest and report as the COLMAP CLI engine. Chunked mapping's windows, keyframe
//! and leftover registration, triangulation and final adjustments run through the same driver
//! ([`super::Backend::Pycolmap`]). The plan of a pycolmap run is the pipeline's
//! (`pipeline::reconstruct::pycolmap_plan`); this module only knows pycolmap.
//!
//! The stages are run by a small driver script, `driver.py` beside this file, built into the
//! binary (`include_str!`) so that an installed binary needs no extra file; at run time it is
//! written to `WS/logs/vq3d_pycolmap.py` (the command lines in `report.json` name it, and it
//! can be rerun by hand). Before anything runs, the driver's `--stage probe` lists every option
//! of pycolmap's option structs with its type; each stage's option list, written in COLMAP's
//! command-line names, is translated and checked against that listing
//! ([`crate::colmap::options_version::to_pycolmap`]), so that a misspelled or absent option
//! stops the run naming it.
//!
//! The interpreter: `--pycolmap-python PATH`, else `VQ3D_PYCOLMAP_PYTHON`, else the venv that
//! `docker/install-deps.sh` makes ([`DEFAULT_PYTHON`]).

use std::path::{Path, PathBuf};

use crate::colmap::options_version::{self, MapperKind, OptionError, PycolmapListing, StageKind};
use crate::process;

/// An option list: (name, value) pairs.
pub type Options = Vec<(String, String)>;

/// The driver script, as built into the binary.
pub const DRIVER: &str = include_str!("driver.py");
/// The fingerprint of the driver's text, which stages run on pycolmap key on.
pub fn driver_fingerprint() -> String {
    let mut f = crate::fingerprint::Fingerprint::new("pycolmap-driver");
    f.field(DRIVER);
    f.finish()
}

/// Its file name in `WS/logs/`.
pub const DRIVER_FILE: &str = "vq3d_pycolmap.py";
/// The variable that names the interpreter when no option does.
pub const PYTHON_ENV: &str = "VQ3D_PYCOLMAP_PYTHON";
/// Where `docker/install-deps.sh` puts pycolmap's virtual environment.
pub const DEFAULT_PYTHON: &str = "/opt/vq3d-colmap/pycolmap-venv/bin/python";

/// The interpreter to use: the option, else [`PYTHON_ENV`], else [`DEFAULT_PYTHON`].
pub fn python_path(option: Option<&Path>) -> PathBuf {
    option
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os(PYTHON_ENV).filter(|v| !v.is_empty()).map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(DEFAULT_PYTHON))
}

#[derive(Debug, thiserror::Error)]
pub enum PycolmapError {
    #[error(
        "--engine pycolmap: {} {how}. Install pycolmap with `bash docker/install-deps.sh` (a virtual environment at {DEFAULT_PYTHON}), or name a Python that can `import pycolmap` with --pycolmap-python PATH or {PYTHON_ENV}",
        python.display()
    )]
    Missing { python: PathBuf, how: String },
    #[error("--engine pycolmap: the driver's option probe ({}) printed no listing: {message}", python.display())]
    Probe { python: PathBuf, message: String },
    #[error("--engine pycolmap: {0}")]
    Option(#[from] OptionError),
    #[error("--engine pycolmap: {0}")]
    Unsupported(String),
}

/// A pycolmap installation that answered the probe.
#[derive(Clone, Debug)]
pub struct Pycolmap {
    pub python: PathBuf,
    pub listing: PycolmapListing,
}

impl Pycolmap {
    /// Runs the driver's `--stage probe` with `python` (the script passed with `-c`, so no file
    /// is written before the options are known to be valid).
    pub async fn detect(python: &Path) -> Result<Self, PycolmapError> {
        let spec = process::Spec::new(python).args(["-c", DRIVER, "--stage", "probe"]);
        let missing = |how: String| PycolmapError::Missing { python: python.to_path_buf(), how };
        let out = process::output(spec).await.map_err(|e| match e {
            process::ProcessError::Spawn { source, .. } => missing(format!("cannot be run ({source})")),
            other => missing(other.to_string()),
        })?;
        if !out.success() {
            let tail = out.tail_text(3);
            return Err(missing(format!("cannot import pycolmap ({}: {tail})", out.describe_status())));
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().rev().find(|l| l.trim_start().starts_with('{')).unwrap_or("");
        let listing: PycolmapListing = serde_json::from_str(line)
            .map_err(|e| PycolmapError::Probe { python: python.to_path_buf(), message: e.to_string() })?;
        if listing.groups.is_empty() {
            return Err(PycolmapError::Probe { python: python.to_path_buf(), message: "no option groups".into() });
        }
        Ok(Self { python: python.to_path_buf(), listing })
    }

    /// `pycolmap 4.2.1`.
    pub fn version(&self) -> String {
        format!("pycolmap {}", self.listing.version)
    }

    /// The major version (4 for 4.2.1); `None` when the probe's version does not parse.
    pub fn major_version(&self) -> Option<u32> {
        self.listing.version.split('.').next()?.trim().parse().ok()
    }

    /// One stage's option list (COLMAP CLI names) in the driver's names, checked against the
    /// probe, with a note per renamed option.
    pub fn translate_list(
        &self,
        list: &[(String, String)],
        kind: StageKind,
        sequential: bool,
        mapper: MapperKind,
    ) -> Result<(Options, Vec<String>), PycolmapError> {
        let mut out = Vec::with_capacity(list.len() + 1);
        let mut notes = Vec::new();
        for (k, v) in list {
            let tr = options_version::to_pycolmap(k, v, kind, sequential, mapper, &self.listing)?;
            if let Some(note) = &tr.note {
                notes.push(format!("pycolmap {}: `--{}` → `--{}` ({note})", kind.name(), tr.from, tr.to));
            }
            out.push((tr.to, tr.value));
        }
        Ok((out, notes))
    }

    /// A mapping option list in COLMAP's CLI names (a chunked window's, or a final adjustment's)
    /// in the driver's names, checked against the probe.
    pub fn translate_mapping(&self, list: &[(String, String)]) -> Result<Vec<(String, String)>, PycolmapError> {
        let mut out = Vec::with_capacity(list.len());
        for (k, v) in list {
            let tr =
                options_version::to_pycolmap(k, v, StageKind::Mapping, true, MapperKind::Incremental, &self.listing)?;
            out.push((tr.to, tr.value));
        }
        Ok(out)
    }
}
