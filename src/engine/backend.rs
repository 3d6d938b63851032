//! A resolved engine, as the pipeline uses it: one [`Backend`] per way of running COLMAP, each
//! turning an [`Op`] with its options (written in COLMAP's command-line names, whatever the
//! backend) into the [`StageCommand`] that [`crate::colmap::runner`] runs. Chunked mapping
//! (windows, keyframe registration, leftovers, final adjustment) is written once against it,
//! so both backends run the same algorithm; what a backend cannot do is one row of [`Caps`],
//! checked in one place ([`Caps::refuse`]).
//!
//! Nothing here knows a plan, a report or a window: the pipeline owns those.

use std::path::PathBuf;

use crate::colmap::runner::{ProgressKind, StageCommand};

use super::pycolmap::{Pycolmap, PycolmapError};

/// One operation of a reconstruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// SIFT features of the clip's frames into the database.
    Extract,
    /// Matching and geometric verification of the clip's frames: sequential (each frame with
    /// the next ones) or exhaustive (every pair).
    Match { sequential: bool },
    /// Pairs (or raw matches) from a list, imported and verified (`matches_importer`): loop
    /// pairs and exact matching. pycolmap matches and verifies a pair list
    /// (`match_image_pairs`) but has no import of raw matches: see [`Caps`].
    ImportMatches,
    /// The incremental mapper over a database (an image list restricts it to a window).
    Map,
    /// New frames into an existing model by PnP against its points; no pose of the model moves
    /// (COLMAP's `image_registrator`).
    RegisterImages,
    /// New points from the database's matches between a model's posed frames; poses and
    /// intrinsics held (COLMAP's `point_triangulator`).
    Triangulate,
    /// One global bundle adjustment of a model (COLMAP's `bundle_adjuster`).
    Adjust,
}

impl Op {
    /// COLMAP's command for it.
    pub fn colmap_command(self) -> &'static str {
        match self {
            Op::Extract => "feature_extractor",
            Op::Match { sequential: true } => "sequential_matcher",
            Op::Match { sequential: false } => "exhaustive_matcher",
            Op::ImportMatches => "matches_importer",
            Op::Map => "mapper",
            Op::RegisterImages => "image_registrator",
            Op::Triangulate => "point_triangulator",
            Op::Adjust => "bundle_adjuster",
        }
    }

    /// The pycolmap driver's `--stage` for it.
    pub fn driver_stage(self) -> &'static str {
        match self {
            Op::Extract => "features",
            Op::Match { .. } => "matching",
            Op::ImportMatches => "import_pairs",
            Op::Map => "mapping",
            Op::RegisterImages => "register",
            Op::Triangulate => "triangulate",
            Op::Adjust => "bundle_adjust",
        }
    }
}

/// What a backend can do beyond the operations every backend has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Caps {
    /// Loop pairs matched and verified from a pair list (`matches_importer --match_type
    /// pairs`, pycolmap's `match_image_pairs`).
    pub loop_pairs: bool,
    /// A FLANN vocabulary tree (COLMAP 3.8's format) for loop detection.
    pub vocab_tree: bool,
    /// Matches computed in Rust imported and verified (`matches_importer --match_type raw`;
    /// pycolmap has no import of raw matches).
    pub exact_matching: bool,
    /// The global mapper.
    pub global_mapper: bool,
    /// Threads for the final adjustment (3.8's `bundle_adjuster` has no thread option).
    pub adjust_threads: bool,
}

/// A capability a run asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    LoopPairs,
    VocabTree,
    ExactMatching,
    GlobalMapper,
}

impl Need {
    fn what(self) -> &'static str {
        match self {
            Need::LoopPairs => "loop pairs (--loop-pairs, or the profile's `loop_pairs`)",
            Need::VocabTree => "--vocab-tree (COLMAP 3.8's FLANN vocabulary trees; COLMAP 4 reads faiss ones)",
            Need::ExactMatching => {
                "exact matching (--exact-matching, or the profile's `exact_matching`), verified by COLMAP's CLI `matches_importer`"
            }
            Need::GlobalMapper => {
                "the global mapper (the profile's `mapper_type = \"global\"`), which vq3d-colmap runs through pycolmap"
            }
        }
    }
}

impl Caps {
    pub fn has(&self, need: Need) -> bool {
        match need {
            Need::LoopPairs => self.loop_pairs,
            Need::VocabTree => self.vocab_tree,
            Need::ExactMatching => self.exact_matching,
            Need::GlobalMapper => self.global_mapper,
        }
    }

    /// The first of `needs` this backend lacks, as the one message every refusal uses.
    pub fn refuse(&self, engine: &str, needs: &[Need]) -> Option<String> {
        let other = if engine == "pycolmap" { "colmap" } else { "pycolmap" };
        needs
            .iter()
            .find(|n| !self.has(**n))
            .map(|n| format!("--engine {engine} cannot run {}: drop it, or use --engine {other} (or auto)", n.what()))
    }
}

/// The capabilities of the `colmap` binary (3.8 on Debian 12).
pub const COLMAP_CLI_CAPS: Caps =
    Caps { loop_pairs: true, vocab_tree: true, exact_matching: true, global_mapper: false, adjust_threads: false };
/// The capabilities of pycolmap 4.x.
pub const PYCOLMAP_CAPS: Caps =
    Caps { loop_pairs: true, vocab_tree: false, exact_matching: false, global_mapper: true, adjust_threads: true };

/// What runs an operation.
#[derive(Clone, Debug, Default)]
pub enum Backend {
    /// The `colmap` binary: each op is its command.
    #[default]
    ColmapCli,
    /// pycolmap's driver, written to `script` (its interpreter is the stage's program): each op
    /// is one `--stage`, options translated to pycolmap's names and checked against the probe.
    Pycolmap { pycolmap: Pycolmap, script: PathBuf },
}

impl Backend {
    pub fn name(&self) -> &'static str {
        match self {
            Backend::ColmapCli => "colmap",
            Backend::Pycolmap { .. } => "pycolmap",
        }
    }

    pub fn caps(&self) -> Caps {
        match self {
            Backend::ColmapCli => COLMAP_CLI_CAPS,
            Backend::Pycolmap { .. } => PYCOLMAP_CAPS,
        }
    }

    /// The command for `op` with `options` in COLMAP's CLI names, translated to the backend's.
    /// For [`Op::Adjust`] the options are `bundle_adjuster`'s (`BundleAdjustment.*`) plus the
    /// mapper's `Mapper.*` for pycolmap, which adjusts with the mapper's global schedule: there
    /// the `BundleAdjustment.*` ones are moved to their `Mapper.ba_global_*` / `Mapper.ba_*`
    /// names. Used for the mapping operations, whose lists the pipeline keeps in CLI names.
    pub fn command(
        &self,
        stage: String,
        op: Op,
        options: Vec<(String, String)>,
        progress: ProgressKind,
        total_images: u64,
    ) -> Result<StageCommand, PycolmapError> {
        let options = match self {
            Backend::ColmapCli if op == Op::Adjust => {
                options.into_iter().filter(|(k, _)| !k.starts_with("Mapper.")).collect()
            }
            Backend::ColmapCli => options,
            Backend::Pycolmap { pycolmap, .. } => {
                let options = if op == Op::Adjust { adjuster_as_mapper(options)? } else { options };
                let mut all = pycolmap.translate_mapping(&options)?;
                all.push(("mapper".into(), "incremental".into()));
                all
            }
        };
        self.stage_command(stage, op, options, progress, total_images)
    }

    /// The command for `op` with `options` already in the backend's names (a whole-clip
    /// stage, whose lists the pipeline translates once with a note per renamed option).
    pub fn stage_command(
        &self,
        stage: String,
        op: Op,
        options: Vec<(String, String)>,
        progress: ProgressKind,
        total_images: u64,
    ) -> Result<StageCommand, PycolmapError> {
        let (command, options) = match self {
            Backend::ColmapCli => (op.colmap_command().to_string(), options),
            Backend::Pycolmap { script, .. } => {
                let mut all = vec![("stage".to_string(), op.driver_stage().to_string())];
                all.extend(options);
                (script.display().to_string(), all)
            }
        };
        Ok(StageCommand { stage, command, options, extra_args: Vec::new(), progress, total_images })
    }

    /// What a stage's fingerprint keys on in place of its command: the COLMAP command for the
    /// binary (the binary's version is checked apart); for pycolmap its version, the stage and
    /// the driver's text (the script's path is the workspace's and decides nothing).
    pub fn fingerprint_command(&self, stage: &str, cmd: &StageCommand) -> String {
        match self {
            Backend::ColmapCli => cmd.command.clone(),
            Backend::Pycolmap { pycolmap, .. } => {
                format!("{} {stage} driver {}", pycolmap.version(), super::pycolmap::driver_fingerprint())
            }
        }
    }
}

/// `bundle_adjuster`'s options in the names of the mapper's global adjustment, which is what
/// pycolmap's driver runs; the `Mapper.*` options pass as they are, and a `BundleAdjustment.*`
/// one wins over the mapper's own value.
fn adjuster_as_mapper(options: Vec<(String, String)>) -> Result<Vec<(String, String)>, PycolmapError> {
    let mut out: Vec<(String, String)> = Vec::with_capacity(options.len());
    let mut moved = Vec::new();
    for (k, v) in options {
        let Some(leaf) = k.strip_prefix("BundleAdjustment.") else {
            out.push((k, v));
            continue;
        };
        let to = match leaf {
            "max_num_iterations" => "Mapper.ba_global_max_num_iterations",
            "function_tolerance" => "Mapper.ba_global_function_tolerance",
            "refine_focal_length" => "Mapper.ba_refine_focal_length",
            "refine_principal_point" => "Mapper.ba_refine_principal_point",
            "refine_extra_params" => "Mapper.ba_refine_extra_params",
            _ => {
                return Err(PycolmapError::Unsupported(format!(
                    "`--{k}` (a `bundle_adjuster` option) has no counterpart in pycolmap's global adjustment; the final adjustment takes max_num_iterations, function_tolerance and refine_focal_length / refine_principal_point / refine_extra_params"
                )));
            }
        };
        moved.push((to.to_string(), v));
    }
    for (k, v) in moved {
        match out.iter_mut().find(|(o, _)| *o == k) {
            Some(slot) => slot.1 = v,
            None => out.push((k, v)),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adjuster_options_move_to_the_mappers_global_schedule() {
        let o = vec![
            ("Mapper.ba_global_max_num_iterations".to_string(), "30".to_string()),
            ("BundleAdjustment.max_num_iterations".to_string(), "10".to_string()),
            ("input_path".to_string(), "/m".to_string()),
        ];
        let out = adjuster_as_mapper(o).unwrap();
        assert_eq!(out.iter().filter(|(k, _)| k == "Mapper.ba_global_max_num_iterations").count(), 1);
        assert!(out.contains(&("Mapper.ba_global_max_num_iterations".into(), "10".into())));
        assert!(out.contains(&("input_path".into(), "/m".into())));
        let e = adjuster_as_mapper(vec![("BundleAdjustment.loss_function_type".into(), "x".into())]).unwrap_err();
        assert!(e.to_string().contains("BundleAdjustment.loss_function_type"), "{e}");
    }

    #[test]
    fn the_cli_adjusts_with_bundle_adjusters_options_only() {
        let o = vec![
            ("Mapper.num_threads".to_string(), "2".to_string()),
            ("BundleAdjustment.max_num_iterations".to_string(), "10".to_string()),
        ];
        let c = Backend::ColmapCli.command("ba".into(), Op::Adjust, o, ProgressKind::None, 0).unwrap();
        assert_eq!(c.command, "bundle_adjuster");
        assert_eq!(c.options, vec![("BundleAdjustment.max_num_iterations".to_string(), "10".to_string())]);
    }

    #[test]
    fn one_refusal_message_names_the_need_and_the_other_engine() {
        let m = PYCOLMAP_CAPS.refuse("pycolmap", &[Need::LoopPairs, Need::ExactMatching]).unwrap();
        assert!(m.contains("exact matching") && m.contains("--engine colmap"), "{m}");
        assert!(COLMAP_CLI_CAPS.refuse("colmap", &[Need::LoopPairs, Need::ExactMatching]).is_none());
        let m = COLMAP_CLI_CAPS.refuse("colmap", &[Need::GlobalMapper]).unwrap();
        assert!(m.contains("global mapper") && m.contains("--engine pycolmap"), "{m}");
    }
}
