//! The pycolmap engine: `reconstruct --engine pycolmap` runs feature extraction, sequential or
//! exhaustive matching and the incremental or global mapper through COLMAP 4.x's Python
//! package, one stage per child process of [`crate::process`] (own process group, log,
//! progress from COLMAP's glog lines, cancellation, timeout), into the same workspace,
//! staging, manifest and report as the COLMAP CLI engine. Chunked mapping's windows and final
//! adjustments run through the same driver ([`crate::pipeline::chunked::stage::WindowEngine`]).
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
use crate::colmap::profile::Matcher;
use crate::colmap::profile::Profile;
use crate::colmap::runner::{ProgressKind, StageCommand};
use crate::ego4d::intrinsics::FixedCamera;
use crate::pipeline::chunked::stage::WindowEngine;
use crate::pipeline::reconstruct::options::ReconstructOptions;
use crate::pipeline::reconstruct::plan::{self, ChunkedPlan, Paths, Planned, StageOptions, stage_fingerprint};
use crate::pipeline::reconstruct::{ReconstructError, ReconstructReport};
use crate::process;

/// The driver script, as built into the binary.
pub const DRIVER: &str = include_str!("driver.py");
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

/// `reconstruct --engine pycolmap`, before the workspace is touched: probes the installation,
/// builds the stages' option lists as for the CLI and translates them to pycolmap's names (refusing what it does not have).
pub async fn prepare(
    opts: &ReconstructOptions,
    profile: &Profile,
    paths: &Paths,
    fixed_camera: Option<&FixedCamera>,
    report: &mut ReconstructReport,
) -> Result<(StageOptions, Pycolmap), ReconstructError> {
    report.engine = crate::engine::Engine::Pycolmap.name().into();
    if let Some(v) = &opts.vocab_tree {
        return Err(ReconstructError::Input(format!(
            "--vocab-tree {}: COLMAP 4.x reads faiss vocabulary trees, not 3.8's FLANN ones; loop detection is not offered with --engine pycolmap",
            v.display()
        )));
    }
    let py = Pycolmap::detect(&python_path(opts.pycolmap_python.as_deref()))
        .await
        .map_err(|e| ReconstructError::Input(e.to_string()))?;
    report.colmap_version = py.version();
    report.colmap_banner = format!("{} ({})", py.version(), py.python.display());
    // CUDA: pycolmap's wheels for Linux are CPU builds; the driver passes Device.cpu.
    let mut stages = plan::stage_options(opts, profile, false, paths, fixed_camera)?;
    report.matcher = Some(stages.matcher);
    // pycolmap's final adjustment of merged chunks takes the mapper's global schedule
    // (`[mapper]`'s `Mapper.ba_global_*`); `bundle_adjuster`'s own options are 3.8's. Without
    // chunking nothing adjusts at the end, and such options change nothing.
    let ba_given = !profile.stage("bundle_adjuster").is_empty()
        || opts.extra_options.iter().any(|(t, _, _)| t == "bundle_adjuster");
    if ba_given && stages.chunking.is_some() {
        return Err(ReconstructError::Input(format!(
            "--engine pycolmap: profile {} or --colmap-option sets `bundle_adjuster` options, which are COLMAP 3.8's; pycolmap's final adjustment of merged chunks uses the mapper's global schedule (`Mapper.ba_global_max_num_iterations`, `Mapper.ba_global_function_tolerance`, … in `[mapper]`)",
            profile.name
        )));
    }
    let t = py.translate(&mut stages, profile.mapper_type).map_err(|e| ReconstructError::Input(e.to_string()))?;
    for n in &t.notes {
        tracing::info!("{n}");
    }
    report.option_notes = t.notes;
    Ok((stages, py))
}

/// A pycolmap installation that answered the probe.
#[derive(Clone, Debug)]
pub struct Pycolmap {
    pub python: PathBuf,
    pub listing: PycolmapListing,
}

/// What the translation of one run's options decided.
#[derive(Clone, Debug, Default)]
pub struct Translation {
    /// One line per option whose name changed (for `report.json`'s `option_notes`).
    pub notes: Vec<String>,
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

    /// Translates every stage's option list (COLMAP CLI names, as [`crate::pipeline::reconstruct::plan::stage_options`]
    /// builds them) into the driver's names, checked against the probe; adds the driver's own
    /// arguments (matcher, mapper).
    pub fn translate(&self, stages: &mut StageOptions, mapper: MapperKind) -> Result<Translation, PycolmapError> {
        if stages.loops.is_some() {
            return Err(PycolmapError::Unsupported(
                "loop pairs (--loop-pairs, or the profile's `loop_pairs`) are matched by COLMAP 3.8's matches_importer; turn them off (--loop-pairs 0) or use --engine colmap".into(),
            ));
        }
        if stages.exact.is_some() {
            return Err(PycolmapError::Unsupported(
                "exact matching (--exact-matching, or the profile's `exact_matching`) is verified by COLMAP's CLI `matches_importer`; drop it or use --engine colmap".into(),
            ));
        }
        if let Some(c) = &mut stages.chunking {
            if c.options.stride > 1 {
                return Err(PycolmapError::Unsupported(format!(
                    "--chunk-stride {} registers the frames between keyframes with COLMAP's CLI `image_registrator` and `point_triangulator`; drop it (--chunk-stride 1) or use --engine colmap",
                    c.options.stride
                )));
            }
            if mapper != MapperKind::Incremental {
                return Err(PycolmapError::Unsupported(
                    "chunked mapping (--chunk-frames, or the profile's `[chunking]`) maps each window with the incremental mapper; the global mapper maps the whole clip at once (--chunk-frames 0, or a profile without `[chunking]`)".into(),
                ));
            }
            // Windows and the final adjustment add their own options to the mapper's, in these
            // names, and translate each list (checked here once, as the single mapper's).
            c.cli_mapper = Some(stages.mapper.clone());
            c.ba_options.clear();
        }
        let sequential = stages.matcher == Matcher::Sequential;
        let mut t = Translation::default();
        for (kind, list) in [
            (StageKind::Features, &mut stages.feature_extractor),
            (StageKind::Matching, &mut stages.matching),
            (StageKind::Mapping, &mut stages.mapper),
        ] {
            let mut out = Vec::with_capacity(list.len() + 1);
            for (k, v) in list.iter() {
                let tr = options_version::to_pycolmap(k, v, kind, sequential, mapper, &self.listing)?;
                if let Some(note) = &tr.note {
                    t.notes.push(format!("pycolmap {}: `--{}` → `--{}` ({note})", kind.name(), tr.from, tr.to));
                }
                out.push((tr.to, tr.value));
            }
            match kind {
                StageKind::Matching => {
                    out.push(("matcher".into(), if sequential { "sequential" } else { "exhaustive" }.into()));
                    if sequential && quadratic_in_cli_names(list) {
                        out.push(("sequential_pairs".into(), "3.8".into()));
                        t.notes.push(QUADRATIC_NOTE.into());
                    }
                }
                StageKind::Mapping => out.push(("mapper".into(), mapper.name().into())),
                StageKind::Features => {}
            }
            *list = out;
        }
        Ok(t)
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

    /// The stages as [`Planned`] commands of the orchestrator (names `feature_extractor`,
    /// `matcher`, `mapper`, so staging, checks and commits are the CLI engine's), with
    /// fingerprints chained from `input_fp` that also cover the pycolmap version and the
    /// driver's text. Writes the driver to `logs/`.
    pub fn stages(
        &self,
        opts: StageOptions,
        input_fp: &str,
        num_frames: u64,
        logs: &Path,
    ) -> std::io::Result<Vec<Planned>> {
        let script = logs.join(DRIVER_FILE);
        crate::io_util::write_bytes_atomic(&script, DRIVER.as_bytes())?;
        let mut f = crate::fingerprint::Fingerprint::new("pycolmap-driver");
        f.field(DRIVER);
        let driver_fp = f.finish();
        let mk = |name: &'static str, stage: &str, options: Vec<(String, String)>, progress| {
            let mut all = vec![("stage".to_string(), stage.to_string())];
            all.extend(options);
            StageCommand {
                stage: name.into(),
                command: script.display().to_string(),
                options: all,
                extra_args: Vec::new(),
                progress,
                total_images: num_frames,
            }
        };
        let list = [
            ("feature_extractor", mk("feature_extractor", "features", opts.feature_extractor, ProgressKind::Files)),
            ("matcher", mk("matcher", "matching", opts.matching, ProgressKind::Matching)),
            ("mapper", mk("mapper", "mapping", opts.mapper, ProgressKind::Registering)),
        ];
        let mut chunking = opts.chunking;
        let engine = WindowEngine::Pycolmap { pycolmap: self.clone(), script: script.clone() };
        let mut prev = input_fp.to_string();
        Ok(list
            .into_iter()
            .map(|(name, cmd)| {
                // The script's path is the workspace's; its text and pycolmap's version are
                // what decide the result.
                let mut keyed = cmd.clone();
                keyed.command = format!("{} {} driver {driver_fp}", self.version(), name);
                let mut fingerprint = stage_fingerprint(&prev, &keyed);
                let mut chunked = None;
                if name == "mapper"
                    && let Some(c) = chunking.take()
                {
                    let (plan, f) = ChunkedPlan::new(fingerprint, c, engine.clone());
                    chunked = Some(plan);
                    fingerprint = f;
                }
                prev = fingerprint.clone();
                Planned { name, program: self.python.clone(), cmd, fingerprint, loops: None, exact: None, chunked }
            })
            .collect())
    }
}

/// What the driver's `--sequential_pairs 3.8` does, for `report.json`'s option notes.
const QUADRATIC_NOTE: &str = "pycolmap matching: `SequentialMatching.quadratic_overlap` with overlap N pairs each frame with the next N-1 and the 2^k-th in COLMAP 3.8-3.10, with the 2^k-th only in COLMAP >= 3.11; a second, linear pass over the next N-1 frames matches 3.8's pairs (pairs already matched are skipped)";

/// Whether a matching option list, in COLMAP's CLI names, turns on quadratic overlap: a
/// profile written in those names means 3.8's pairs; one that sets pycolmap's
/// `pairing.quadratic_overlap` itself gets COLMAP 4's.
fn quadratic_in_cli_names(list: &[(String, String)]) -> bool {
    list.iter().any(|(k, v)| k == "SequentialMatching.quadratic_overlap" && matches!(v.as_str(), "1" | "true"))
}
