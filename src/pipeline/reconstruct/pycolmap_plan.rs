//! The plan of a run on pycolmap: the engine chosen (`--engine auto` resolved here, once, with
//! the reason recorded), the stages' option lists translated from COLMAP's CLI names into the
//! driver's, and the stages as [`Planned`] commands with their fingerprints. The engine itself
//! ([`crate::engine::pycolmap`]) knows only pycolmap; what a backend cannot do is refused
//! through [`crate::engine::Caps::refuse`], one message for every such case.

use std::path::Path;

use crate::colmap::options_version::{MapperKind, StageKind};
use crate::colmap::profile::{Matcher, Profile};
use crate::colmap::runner::ProgressKind;
use crate::ego4d::intrinsics::FixedCamera;
use crate::engine::backend::{COLMAP_CLI_CAPS, PYCOLMAP_CAPS};
use crate::engine::pycolmap::{DRIVER, DRIVER_FILE, Pycolmap, PycolmapError, python_path};
use crate::engine::{Backend, Engine, Need};

use super::options::ReconstructOptions;
use super::plan::{self, Paths, Planned, StageOptions};
use super::{ReconstructError, ReconstructReport};

/// The engine a run uses, and why.
pub struct Choice {
    pub engine: Engine,
    pub pycolmap: Option<Pycolmap>,
    pub reason: String,
}

/// What the run asks for beyond the operations every engine has.
fn needs(opts: &ReconstructOptions, profile: &Profile, stages: &StageOptions) -> Vec<Need> {
    let mut n = Vec::new();
    if stages.loops.is_some() {
        n.push(Need::LoopPairs);
    }
    if stages.exact.is_some() {
        n.push(Need::ExactMatching);
    }
    if opts.vocab_tree.is_some() {
        n.push(Need::VocabTree);
    }
    if profile.mapper_type == MapperKind::Global {
        n.push(Need::GlobalMapper);
    }
    n
}

/// Resolves `opts.engine` before the workspace is touched: `auto` takes pycolmap when its
/// interpreter imports pycolmap >= 4.0, the run needs nothing only the binary has and no
/// `--colmap PATH` names a binary; else the binary. An explicit engine is kept and checked
/// against what the run needs.
pub async fn choose(opts: &ReconstructOptions, profile: &Profile, paths: &Paths) -> Result<Choice, ReconstructError> {
    // The needs do not depend on CUDA or the engine: a plan in CLI names tells them.
    let stages = plan::stage_options(opts, profile, false, paths, None)?;
    let needs = needs(opts, profile, &stages);
    let python = python_path(opts.pycolmap_python.as_deref());
    match opts.engine {
        Engine::Colmap => {
            if let Some(m) = COLMAP_CLI_CAPS.refuse("colmap", &needs) {
                return Err(ReconstructError::Input(format!("profile {}: {m}", profile.name)));
            }
            Ok(Choice { engine: Engine::Colmap, pycolmap: None, reason: "--engine colmap".into() })
        }
        Engine::Pycolmap => {
            if let Some(m) = PYCOLMAP_CAPS.refuse("pycolmap", &needs) {
                return Err(ReconstructError::Input(m));
            }
            let py = Pycolmap::detect(&python).await.map_err(|e| ReconstructError::Input(e.to_string()))?;
            Ok(Choice { engine: Engine::Pycolmap, pycolmap: Some(py), reason: "--engine pycolmap".into() })
        }
        Engine::Auto => {
            let colmap = |reason: String| Choice { engine: Engine::Colmap, pycolmap: None, reason };
            if let Some(m) = PYCOLMAP_CAPS.refuse("pycolmap", &needs) {
                return Ok(colmap(format!("auto: the colmap binary, because {m}")));
            }
            // A binary named on the command line is a choice of the binary.
            if opts.colmap != Path::new("colmap") {
                return Ok(colmap(format!("auto: the colmap binary named by --colmap {}", opts.colmap.display())));
            }
            match Pycolmap::detect(&python).await {
                Ok(py) if py.major_version().is_some_and(|v| v >= 4) => {
                    let reason = format!("auto: {} imports from {}", py.version(), python.display());
                    Ok(Choice { engine: Engine::Pycolmap, pycolmap: Some(py), reason })
                }
                Ok(py) => Ok(colmap(format!(
                    "auto: the colmap binary, because {} at {} is older than 4.0",
                    py.version(),
                    python.display()
                ))),
                Err(e) if needs.contains(&Need::GlobalMapper) => Err(ReconstructError::Input(format!(
                    "profile {} runs the global mapper, which needs pycolmap: {e}",
                    profile.name
                ))),
                Err(e) => {
                    let why = match &e {
                        PycolmapError::Missing { how, .. } => how.clone(),
                        other => other.to_string(),
                    };
                    Ok(colmap(format!("auto: the colmap binary, because {} {why}", python.display())))
                }
            }
        }
    }
}

/// A run on pycolmap, before the workspace is touched: builds the stages' option lists as for
/// the CLI and translates them to pycolmap's names.
pub fn prepare(
    py: &Pycolmap,
    opts: &ReconstructOptions,
    profile: &Profile,
    paths: &Paths,
    fixed_camera: Option<&FixedCamera>,
    report: &mut ReconstructReport,
) -> Result<StageOptions, ReconstructError> {
    report.colmap_version = py.version();
    report.colmap_banner = format!("{} ({})", py.version(), py.python.display());
    // CUDA: pycolmap's wheels for Linux are CPU builds; the driver passes Device.cpu.
    let mut stages = plan::stage_options(opts, profile, false, paths, fixed_camera)?;
    report.matcher = Some(stages.matcher);
    let notes = translate(py, &mut stages, profile.mapper_type).map_err(|e| ReconstructError::Input(e.to_string()))?;
    for n in &notes {
        tracing::info!("{n}");
    }
    report.option_notes = notes;
    Ok(stages)
}

/// Translates every stage's option list (COLMAP CLI names, as [`plan::stage_options`] builds
/// them) into the driver's names, checked against the probe, and adds the driver's own
/// arguments (matcher, mapper); returns one note per renamed option. Chunked mapping keeps the
/// mapper's and the final adjustment's lists in CLI names: each window, registration and
/// adjustment translates its own ([`Backend::command`]).
pub fn translate(py: &Pycolmap, stages: &mut StageOptions, mapper: MapperKind) -> Result<Vec<String>, PycolmapError> {
    let mut needs = Vec::new();
    if stages.loops.is_some() {
        needs.push(Need::LoopPairs);
    }
    if stages.exact.is_some() {
        needs.push(Need::ExactMatching);
    }
    if let Some(m) = PYCOLMAP_CAPS.refuse("pycolmap", &needs) {
        return Err(PycolmapError::Unsupported(m));
    }
    if let Some(c) = &mut stages.chunking {
        if mapper != MapperKind::Incremental {
            return Err(PycolmapError::Unsupported(
                "chunked mapping (--chunk-frames, or the profile's `[chunking]`) maps each window with the incremental mapper; the global mapper maps the whole clip at once (--chunk-frames 0, or a profile without `[chunking]`)".into(),
            ));
        }
        c.cli_mapper = Some(stages.mapper.clone());
        // The final adjustment's options are checked now, not after the windows ran.
        let mut ba = stages.mapper.clone();
        ba.extend(c.ba_options.iter().cloned());
        Backend::Pycolmap { pycolmap: py.clone(), script: "driver".into() }.command(
            "check".into(),
            crate::engine::Op::Adjust,
            ba,
            ProgressKind::None,
            0,
        )?;
    }
    let sequential = stages.matcher == Matcher::Sequential;
    let mut notes = Vec::new();
    for (kind, list) in [
        (StageKind::Features, &mut stages.feature_extractor),
        (StageKind::Matching, &mut stages.matching),
        (StageKind::Mapping, &mut stages.mapper),
    ] {
        let (mut out, n) = py.translate_list(list, kind, sequential, mapper)?;
        notes.extend(n);
        match kind {
            StageKind::Matching => {
                out.push(("matcher".into(), if sequential { "sequential" } else { "exhaustive" }.into()));
                if sequential && quadratic_in_cli_names(list) {
                    out.push(("sequential_pairs".into(), "3.8".into()));
                    notes.push(QUADRATIC_NOTE.into());
                }
            }
            StageKind::Mapping => out.push(("mapper".into(), mapper.name().into())),
            StageKind::Features => {}
        }
        *list = out;
    }
    if let Some((_, list)) = &mut stages.loops {
        let (out, n) = loop_list(py, list, sequential, mapper)?;
        notes.extend(n);
        *list = out;
    }
    if let Some(r) = &mut stages.retrieve {
        // The rounds translate the mapper's list (kept in CLI names) themselves.
        let (out, n) = loop_list(py, &r.import, sequential, mapper)?;
        notes.extend(n);
        r.import = out;
    }
    Ok(notes)
}

/// The loop stage's list (`matches_importer`'s, in CLI names) for the driver's `import_pairs`
/// (pycolmap's `match_image_pairs`): the pair list's path passes as it is, the matching and
/// verification options are translated as the matcher's are.
fn loop_list(
    py: &Pycolmap,
    list: &[(String, String)],
    sequential: bool,
    mapper: MapperKind,
) -> Result<(crate::engine::pycolmap::Options, Vec<String>), PycolmapError> {
    let mut plain = Vec::new();
    let mut rest = Vec::new();
    for (k, v) in list {
        match k.as_str() {
            "match_list_path" => plain.push((k.clone(), v.clone())),
            // Raw matches are exact matching's, which `prepare` refused before this.
            "match_type" if v != "pairs" => {
                return Err(PycolmapError::Unsupported(format!(
                    "pycolmap matches a pair list, not `--match_type {v}`"
                )));
            }
            "match_type" => {}
            _ => rest.push((k.clone(), v.clone())),
        }
    }
    let (mut out, notes) = py.translate_list(&rest, StageKind::Matching, sequential, mapper)?;
    out.extend(plain);
    Ok((out, notes))
}

/// The stages as [`Planned`] commands of the orchestrator (names `feature_extractor`,
/// `matcher`, `mapper`, so staging, checks and commits are the CLI engine's), planned by
/// [`plan::stages`] with the driver as the backend. Writes the driver to `logs/`.
pub fn stages(
    py: &Pycolmap,
    opts: StageOptions,
    input_fp: &str,
    num_frames: u64,
    logs: &Path,
) -> std::io::Result<Vec<Planned>> {
    let script = logs.join(DRIVER_FILE);
    crate::io_util::write_bytes_atomic(&script, DRIVER.as_bytes())?;
    let engine = Backend::Pycolmap { pycolmap: py.clone(), script };
    // `prepare` refused what the driver lacks (exact matching) before this.
    plan::stages(&engine, &py.python, opts, input_fp, num_frames).map_err(std::io::Error::other)
}

/// What the driver's `--sequential_pairs 3.8` does, for `report.json`'s option notes.
const QUADRATIC_NOTE: &str = "pycolmap matching: `SequentialMatching.quadratic_overlap` with overlap N pairs each frame with the next N-1 and the 2^k-th in COLMAP 3.8-3.10, with the 2^k-th only in COLMAP >= 3.11; a second, linear pass over the next N-1 frames matches 3.8's pairs (pairs already matched are skipped)";

/// Whether a matching option list, in COLMAP's CLI names, turns on quadratic overlap: a
/// profile written in those names means 3.8's pairs; one that sets pycolmap's
/// `pairing.quadratic_overlap` itself gets COLMAP 4's.
fn quadratic_in_cli_names(list: &[(String, String)]) -> bool {
    list.iter().any(|(k, v)| k == "SequentialMatching.quadratic_overlap" && matches!(v.as_str(), "1" | "true"))
}
