//! Options by version: profiles are written once, in COLMAP's command-line names (3.8's, or a
//! newer version's), and this module says what each name is called by the engine that runs
//! them — a COLMAP CLI of another version, or pycolmap 4.x, whose options are nested structs
//! (`IncrementalPipelineOptions().todict()` holds `ba_global_frames_ratio` at the top and
//! `init_min_num_inliers` under `mapper`) — and refuses, naming it, an option the target does
//! not have.
//!
//! For a COLMAP CLI the installed binary's own `colmap <command> -h` listing decides (see
//! [`crate::colmap::runner::OptionSet`]): a name it lacks is translated through
//! [`RENAMED_OPTIONS`] when its twin is listed, and refused otherwise, with the version that
//! added it when [`ADDED_OPTIONS`] knows. For pycolmap the listing is the driver's probe
//! ([`PycolmapListing`], every leaf of every options struct with its type), and the name is
//! mapped by section ([`to_pycolmap`]): `SiftExtraction.X` → `extraction.X` or
//! `extraction.sift.X`, `SiftMatching.X` → `matching.X`, `matching.sift.X` or `verification.…`
//! (3.8 kept geometry options under `SiftMatching`; 3.9 moved them to `TwoViewGeometry.*`),
//! `Mapper.X` → `mapping.X` or `mapping.mapper.X` after the 3.12 renames, `Mapper.tri_X` →
//! `mapping.triangulation.X`. A name already in pycolmap's form (`mapping.mapper.…`) passes
//! as it is, so a profile can set what no CLI version names.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Options renamed between COLMAP versions: `(old name, new name, version that renamed it)`.
/// Applied in whichever direction the installed binary needs.
pub const RENAMED_OPTIONS: &[(&str, &str, (u32, u32))] = &[
    // 3.9: two-view geometry left `SiftMatching`.
    ("SiftMatching.min_num_inliers", "TwoViewGeometry.min_num_inliers", (3, 9)),
    ("SiftMatching.multiple_models", "TwoViewGeometry.multiple_models", (3, 9)),
    ("SiftMatching.compute_relative_pose", "TwoViewGeometry.compute_relative_pose", (3, 9)),
    ("SiftMatching.max_error", "TwoViewGeometry.max_error", (3, 9)),
    ("SiftMatching.confidence", "TwoViewGeometry.confidence", (3, 9)),
    ("SiftMatching.max_num_trials", "TwoViewGeometry.max_num_trials", (3, 9)),
    ("SiftMatching.min_inlier_ratio", "TwoViewGeometry.min_inlier_ratio", (3, 9)),
    // 3.11: Ceres's CPU threading threshold says it is the CPU's (option_manager.cc of 3.11.0).
    ("Mapper.ba_min_num_residuals_for_multi_threading", "Mapper.ba_min_num_residuals_for_cpu_multi_threading", (3, 11)),
    // 3.12: images → frames (rigs).
    ("Mapper.ba_global_images_ratio", "Mapper.ba_global_frames_ratio", (3, 12)),
    ("Mapper.ba_global_images_freq", "Mapper.ba_global_frames_freq", (3, 12)),
    ("Mapper.snapshot_images_freq", "Mapper.snapshot_frames_freq", (3, 12)),
    ("Mapper.fix_existing_images", "Mapper.fix_existing_frames", (3, 12)),
    // 3.13: options shared by every feature type left `Sift*`.
    ("SiftExtraction.use_gpu", "FeatureExtraction.use_gpu", (3, 13)),
    ("SiftExtraction.gpu_index", "FeatureExtraction.gpu_index", (3, 13)),
    ("SiftExtraction.num_threads", "FeatureExtraction.num_threads", (3, 13)),
    ("SiftExtraction.max_image_size", "FeatureExtraction.max_image_size", (3, 13)),
    ("SiftMatching.use_gpu", "FeatureMatching.use_gpu", (3, 13)),
    ("SiftMatching.gpu_index", "FeatureMatching.gpu_index", (3, 13)),
    ("SiftMatching.num_threads", "FeatureMatching.num_threads", (3, 13)),
    ("SiftMatching.guided_matching", "FeatureMatching.guided_matching", (3, 13)),
    ("SiftMatching.max_num_matches", "FeatureMatching.max_num_matches", (3, 13)),
    // 4.0: `bundle_adjuster`'s solver options moved under the Ceres backend (option_manager.cc
    // of the 4.0.0 tag; the refine_* flags stayed `BundleAdjustment.*`). Its GPU options moved
    // too, but 3.8 has none, and every old name here is a 3.8 option.
    ("BundleAdjustment.max_num_iterations", "BundleAdjustmentCeres.max_num_iterations", (4, 0)),
    ("BundleAdjustment.max_linear_solver_iterations", "BundleAdjustmentCeres.max_linear_solver_iterations", (4, 0)),
    ("BundleAdjustment.function_tolerance", "BundleAdjustmentCeres.function_tolerance", (4, 0)),
    ("BundleAdjustment.gradient_tolerance", "BundleAdjustmentCeres.gradient_tolerance", (4, 0)),
    ("BundleAdjustment.parameter_tolerance", "BundleAdjustmentCeres.parameter_tolerance", (4, 0)),
];

/// Options that appeared after 3.8: `(name, version that added it)`, so that refusing one on
/// an older COLMAP can say why.
pub const ADDED_OPTIONS: &[(&str, (u32, u32))] =
    &[("Mapper.max_runtime_seconds", (3, 13)), ("Mapper.ba_global_ignore_redundant_points3D", (3, 13))];

/// The version that added `name`, when known.
pub fn added_in(name: &str) -> Option<(u32, u32)> {
    ADDED_OPTIONS.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
}

/// The name `name` has in the other direction of one rename (old ↔ new), with the version.
pub fn renamed_twin(name: &str) -> Option<(&'static str, (u32, u32))> {
    RENAMED_OPTIONS.iter().find_map(|(old, new, v)| {
        if *old == name {
            Some((*new, *v))
        } else if *new == name {
            Some((*old, *v))
        } else {
            None
        }
    })
}

/// The name of `name` (a 3.8 or newer CLI name) in COLMAP `major.minor`'s CLI, by the rename
/// table alone: newer names for a version at or after the rename, older ones before it.
pub fn cli_name_for(name: &str, major: u32, minor: u32) -> String {
    let mut n = name.to_string();
    // Renames chain at most once per name today; walk both directions until stable.
    for (old, new, since) in RENAMED_OPTIONS {
        if (major, minor) >= *since && n == *old {
            n = new.to_string();
        } else if (major, minor) < *since && n == *new {
            n = old.to_string();
        }
    }
    n
}

/// The stage an option is for (decides which pycolmap groups it may land in).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageKind {
    Features,
    Matching,
    Mapping,
}

impl StageKind {
    pub fn name(self) -> &'static str {
        match self {
            StageKind::Features => "feature extraction",
            StageKind::Matching => "matching",
            StageKind::Mapping => "mapping",
        }
    }
}

/// Which mapper runs (pycolmap: `incremental_mapping` or `global_mapping`; COLMAP ≥ 4.0 CLI:
/// `mapper` or `global_mapper`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MapperKind {
    #[default]
    Incremental,
    Global,
}

impl MapperKind {
    pub fn name(self) -> &'static str {
        match self {
            MapperKind::Incremental => "incremental",
            MapperKind::Global => "global",
        }
    }
}

/// A leaf of pycolmap's options: its type, default and (for an enum) its members.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Leaf {
    /// `bool`, `int`, `float`, `str`, `enum` or `other` (not settable).
    pub kind: String,
    pub default: String,
    #[serde(default)]
    pub members: Option<Vec<String>>,
}

/// Every settable option of pycolmap's stages, from the driver's `--stage probe`: group
/// (`reader`, `extraction`, `matching`, `verification`, `pairing_sequential`,
/// `pairing_exhaustive`, `mapping_incremental`, `mapping_global`) → dotted leaf path → leaf.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PycolmapListing {
    #[serde(rename = "pycolmap")]
    pub version: String,
    pub groups: BTreeMap<String, BTreeMap<String, Leaf>>,
}

/// Why an option cannot be passed to an engine.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptionError {
    /// Neither the name nor any translation of it is an option of this pycolmap; `message`
    /// says where it was looked for and the closest option.
    #[error("option `{option}` is not an option of {message}")]
    Unknown { option: String, message: String },
    #[error("option `{option}` (pycolmap `{path}`): {message}")]
    BadValue { option: String, path: String, message: String },
}

/// One option as the pycolmap driver takes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Translated {
    /// The name as written (profile, override or `reconstruct` itself).
    pub from: String,
    /// The driver's name (`mapping.ba_global_frames_ratio`, or a plain driver argument).
    pub to: String,
    pub value: String,
    /// Why the name changed (a rename, a move between structs), when it did.
    pub note: Option<String>,
}

/// Plain driver arguments (paths, the camera mode): never translated.
pub const DRIVER_ARGS: &[&str] = &["database_path", "image_path", "image_list_path", "output_path", "input_path"];

/// Geometry options 3.8 kept under `SiftMatching` (and 3.9+ under `TwoViewGeometry`), and
/// where pycolmap's `TwoViewGeometryOptions` holds them.
const GEOMETRY: &[(&str, &str)] = &[
    ("min_num_inliers", "verification.min_num_inliers"),
    ("multiple_models", "verification.multiple_models"),
    ("compute_relative_pose", "verification.compute_relative_pose"),
    ("max_error", "verification.ransac.max_error"),
    ("confidence", "verification.ransac.confidence"),
    ("max_num_trials", "verification.ransac.max_num_trials"),
    ("min_inlier_ratio", "verification.ransac.min_inlier_ratio"),
];

/// 3.8 mapper names that pycolmap spells differently, beyond [`RENAMED_OPTIONS`].
const MAPPER_ALIASES: &[(&str, &str)] = &[("local_ba_min_tri_angle", "ba_local_min_tri_angle")];

/// The global mapper's names for the incremental mapper's intrinsics switches (GLOMAP's
/// bundle adjustment), so that a fixed camera stays fixed there too.
const GLOBAL_MAPPER_ALIASES: &[(&str, &str)] = &[
    ("ba_refine_focal_length", "mapper.bundle_adjustment.refine_focal_length"),
    ("ba_refine_principal_point", "mapper.bundle_adjustment.refine_principal_point"),
    ("ba_refine_extra_params", "mapper.bundle_adjustment.refine_extra_params"),
];

impl PycolmapListing {
    /// The group names that stand for `group` in this run (pairing and mapping depend on the
    /// matcher and mapper).
    fn group_key(group: &str, sequential: bool, mapper: MapperKind) -> String {
        match group {
            "pairing" => format!("pairing_{}", if sequential { "sequential" } else { "exhaustive" }),
            "mapping" => format!("mapping_{}", mapper.name()),
            g => g.to_string(),
        }
    }

    /// The leaf at `path` (`group.dotted.leaf`), when the group and leaf exist.
    pub fn leaf(&self, path: &str, sequential: bool, mapper: MapperKind) -> Option<&Leaf> {
        let (group, rest) = path.split_once('.')?;
        self.groups.get(&Self::group_key(group, sequential, mapper))?.get(rest)
    }

    /// Every leaf path of `groups`, for suggestions.
    fn paths<'a>(&'a self, groups: &'a [&str], sequential: bool, mapper: MapperKind) -> Vec<String> {
        let mut out = Vec::new();
        for g in groups {
            if let Some(m) = self.groups.get(&Self::group_key(g, sequential, mapper)) {
                out.extend(m.keys().map(|k| format!("{g}.{k}")));
            }
        }
        out
    }
}

/// The groups an option of `stage` may set.
fn stage_groups(stage: StageKind) -> &'static [&'static str] {
    match stage {
        StageKind::Features => &["reader", "extraction"],
        StageKind::Matching => &["matching", "verification", "pairing"],
        StageKind::Mapping => &["mapping"],
    }
}

/// Where `name` (a COLMAP CLI name or a pycolmap path) may live in pycolmap, in the order
/// tried, with the note to record when the first of them is taken.
fn candidates(name: &str, stage: StageKind, mapper: MapperKind) -> (Vec<String>, Option<String>) {
    let groups = stage_groups(stage);
    if let Some((g, _)) = name.split_once('.')
        && groups.contains(&g)
    {
        return (vec![name.to_string()], None);
    }
    let Some((section, key)) = name.split_once('.') else {
        return (Vec::new(), None);
    };
    let v = |s: &[&str]| s.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    match (stage, section) {
        (StageKind::Features, "ImageReader") => (v(&[&format!("reader.{key}")]), None),
        (StageKind::Features, "SiftExtraction" | "FeatureExtraction") => {
            (v(&[&format!("extraction.{key}"), &format!("extraction.sift.{key}")]), None)
        }
        (StageKind::Matching, "SiftMatching" | "FeatureMatching" | "TwoViewGeometry") => {
            if let Some((_, to)) = GEOMETRY.iter().find(|(k, _)| *k == key) {
                let note = (section == "SiftMatching").then(|| "moved to TwoViewGeometry in COLMAP 3.9".to_string());
                return (v(&[to]), note);
            }
            (v(&[&format!("matching.{key}"), &format!("matching.sift.{key}"), &format!("verification.{key}")]), None)
        }
        (StageKind::Matching, "SequentialMatching" | "ExhaustiveMatching") => (v(&[&format!("pairing.{key}")]), None),
        (StageKind::Mapping, "Mapper") => {
            let mut note = None;
            let mut key = key.to_string();
            if let Some((new, (ma, mi))) = renamed_twin(name)
                && RENAMED_OPTIONS.iter().any(|(old, _, _)| *old == name)
            {
                key = new.trim_start_matches("Mapper.").to_string();
                note = Some(format!("renamed in COLMAP {ma}.{mi}"));
            }
            if let Some((_, to)) = MAPPER_ALIASES.iter().find(|(k, _)| *k == key) {
                key = to.to_string();
                note = Some("pycolmap's name".into());
            }
            if mapper == MapperKind::Global
                && let Some((_, to)) = GLOBAL_MAPPER_ALIASES.iter().find(|(k, _)| *k == key)
            {
                return (vec![format!("mapping.{to}")], Some("the global mapper's bundle adjustment".into()));
            }
            if let Some(tri) = key.strip_prefix("tri_") {
                return (vec![format!("mapping.triangulation.{tri}")], Some("pycolmap's triangulation options".into()));
            }
            (v(&[&format!("mapping.{key}"), &format!("mapping.mapper.{key}")]), note)
        }
        _ => (Vec::new(), None),
    }
}

/// Checks `value` against the leaf's type, as the driver will convert it.
fn check_value(leaf: &Leaf, value: &str) -> Result<(), String> {
    let ok = match leaf.kind.as_str() {
        "bool" => matches!(value.trim().to_ascii_lowercase().as_str(), "0" | "1" | "true" | "false"),
        "int" => value.trim().parse::<i64>().is_ok(),
        "float" => value.trim().parse::<f64>().is_ok(),
        "str" => true,
        "enum" => {
            let short = value.rsplit('.').next().unwrap_or(value);
            leaf.members.as_ref().is_some_and(|m| m.iter().any(|x| x == short))
        }
        _ => return Err(format!("cannot be set (pycolmap type {}, default {})", leaf.kind, leaf.default)),
    };
    if ok {
        Ok(())
    } else {
        let expected = match leaf.kind.as_str() {
            "enum" => format!("one of {}", leaf.members.clone().unwrap_or_default().join(", ")),
            "bool" => "a boolean (0/1/true/false)".into(),
            k => format!("a {k}"),
        };
        Err(format!("{value:?} is not {expected} (default {})", leaf.default))
    }
}

/// Translates one option of `stage` for pycolmap: COLMAP CLI names are mapped to pycolmap's
/// nested options (see the module doc), then checked against `listing` — name and value.
pub fn to_pycolmap(
    name: &str,
    value: &str,
    stage: StageKind,
    sequential: bool,
    mapper: MapperKind,
    listing: &PycolmapListing,
) -> Result<Translated, OptionError> {
    let name = name.trim_start_matches("--");
    if DRIVER_ARGS.contains(&name) {
        return Ok(Translated { from: name.into(), to: name.into(), value: value.into(), note: None });
    }
    if matches!(
        name,
        "ImageReader.single_camera" | "ImageReader.single_camera_per_folder" | "ImageReader.single_camera_per_image"
    ) && stage == StageKind::Features
    {
        // pycolmap takes the camera arrangement as one `camera_mode` argument.
        let on = !matches!(value.trim(), "0" | "false");
        let mode = match (name, on) {
            (_, false) => "auto",
            ("ImageReader.single_camera", true) => "single",
            ("ImageReader.single_camera_per_folder", true) => "per_folder",
            _ => "per_image",
        };
        return Ok(Translated {
            from: name.into(),
            to: "camera_mode".into(),
            value: mode.into(),
            note: Some("pycolmap's camera_mode argument".into()),
        });
    }
    let (tried, note) = candidates(name, stage, mapper);
    for path in &tried {
        if let Some(leaf) = listing.leaf(path, sequential, mapper) {
            check_value(leaf, value).map_err(|message| OptionError::BadValue {
                option: name.into(),
                path: path.clone(),
                message,
            })?;
            let note = if path == name { None } else { note.or_else(|| Some("pycolmap's name".into())) };
            return Ok(Translated { from: name.into(), to: path.clone(), value: value.into(), note });
        }
    }
    // Suggest the closest leaf, by the last component first (the part users misspell).
    let all = listing.paths(stage_groups(stage), sequential, mapper);
    let tail = |s: &str| s.rsplit('.').next().unwrap_or(s).to_string();
    let want = tail(name);
    let suggestion = all
        .iter()
        .map(|c| (strsim::levenshtein(&want, &tail(c)), strsim::levenshtein(name, c), c))
        .min()
        .filter(|(d, _, _)| *d <= want.len().max(3) / 2)
        .map(|(_, _, c)| c.clone());
    let tried = if tried.is_empty() { vec![format!("a section of {}", stage_groups(stage).join(", "))] } else { tried };
    let message = format!(
        "pycolmap {}'s {}{} (looked for {}){}",
        listing.version,
        stage.name(),
        if stage == StageKind::Mapping { format!(" ({} mapper)", mapper.name()) } else { String::new() },
        tried.iter().map(|t| format!("`{t}`")).collect::<Vec<_>>().join(", "),
        suggestion.map(|s| format!("; did you mean `{s}`?")).unwrap_or_default()
    );
    Err(OptionError::Unknown { option: name.into(), message })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing() -> PycolmapListing {
        let leaf = |kind: &str, default: &str| Leaf { kind: kind.into(), default: default.into(), members: None };
        let mut groups: BTreeMap<String, BTreeMap<String, Leaf>> = BTreeMap::new();
        let mut put = |g: &str, k: &str, l: Leaf| {
            groups.entry(g.into()).or_default().insert(k.into(), l);
        };
        put("extraction", "max_image_size", leaf("int", "-1"));
        put("extraction", "sift.max_num_features", leaf("int", "8192"));
        put("reader", "camera_model", leaf("str", "SIMPLE_RADIAL"));
        put("verification", "ransac.max_error", leaf("float", "4.0"));
        put("pairing_sequential", "overlap", leaf("int", "10"));
        put("mapping_incremental", "ba_global_frames_ratio", leaf("float", "1.1"));
        put("mapping_incremental", "ba_refine_focal_length", leaf("bool", "True"));
        put("mapping_incremental", "ba_min_num_residuals_for_cpu_multi_threading", leaf("int", "50000"));
        put("mapping_incremental", "mapper.init_min_num_inliers", leaf("int", "100"));
        put("mapping_incremental", "triangulation.min_angle", leaf("float", "1.5"));
        put("mapping_global", "mapper.bundle_adjustment.refine_focal_length", leaf("bool", "True"));
        put(
            "mapping_incremental",
            "mapper.image_selection_method",
            Leaf {
                kind: "enum".into(),
                default: "ImageSelectionMethod.MIN_UNCERTAINTY".into(),
                members: Some(vec!["MIN_UNCERTAINTY".into(), "MAX_VISIBLE_POINTS_NUM".into()]),
            },
        );
        PycolmapListing { version: "4.2.1".into(), groups }
    }

    fn tr(name: &str, value: &str, stage: StageKind, mapper: MapperKind) -> Result<Translated, OptionError> {
        to_pycolmap(name, value, stage, true, mapper, &listing())
    }

    #[test]
    fn cli_names_follow_the_version() {
        assert_eq!(cli_name_for("Mapper.ba_global_images_ratio", 3, 8), "Mapper.ba_global_images_ratio");
        assert_eq!(cli_name_for("Mapper.ba_global_images_ratio", 3, 12), "Mapper.ba_global_frames_ratio");
        assert_eq!(cli_name_for("Mapper.ba_global_frames_ratio", 3, 8), "Mapper.ba_global_images_ratio");
        assert_eq!(cli_name_for("SiftMatching.min_num_inliers", 3, 9), "TwoViewGeometry.min_num_inliers");
        assert_eq!(cli_name_for("SiftMatching.use_gpu", 3, 12), "SiftMatching.use_gpu");
        assert_eq!(cli_name_for("SiftMatching.use_gpu", 4, 0), "FeatureMatching.use_gpu");
        assert_eq!(added_in("Mapper.max_runtime_seconds"), Some((3, 13)));
        let threads = "Mapper.ba_min_num_residuals_for_multi_threading";
        assert_eq!(cli_name_for(threads, 3, 10), threads);
        assert_eq!(cli_name_for(threads, 3, 11), "Mapper.ba_min_num_residuals_for_cpu_multi_threading");
        assert_eq!(cli_name_for("Mapper.ba_min_num_residuals_for_cpu_multi_threading", 3, 8), threads);
    }

    #[test]
    fn sections_map_to_pycolmap_structs() {
        let i = MapperKind::Incremental;
        let t = tr("Mapper.ba_global_images_ratio", "1.4", StageKind::Mapping, i).unwrap();
        assert_eq!(t.to, "mapping.ba_global_frames_ratio");
        assert!(t.note.unwrap().contains("3.12"));
        let t = tr("Mapper.ba_min_num_residuals_for_multi_threading", "1000", StageKind::Mapping, i).unwrap();
        assert_eq!(t.to, "mapping.ba_min_num_residuals_for_cpu_multi_threading");
        assert!(t.note.unwrap().contains("3.11"));
        assert_eq!(
            tr("Mapper.init_min_num_inliers", "50", StageKind::Mapping, i).unwrap().to,
            "mapping.mapper.init_min_num_inliers"
        );
        assert_eq!(
            tr("Mapper.tri_min_angle", "2", StageKind::Mapping, i).unwrap().to,
            "mapping.triangulation.min_angle"
        );
        assert_eq!(
            tr("SiftExtraction.max_image_size", "640", StageKind::Features, i).unwrap().to,
            "extraction.max_image_size"
        );
        assert_eq!(
            tr("SiftExtraction.max_num_features", "640", StageKind::Features, i).unwrap().to,
            "extraction.sift.max_num_features"
        );
        assert_eq!(
            tr("SiftMatching.max_error", "2", StageKind::Matching, i).unwrap().to,
            "verification.ransac.max_error"
        );
        assert_eq!(
            tr("TwoViewGeometry.max_error", "2", StageKind::Matching, i).unwrap().to,
            "verification.ransac.max_error"
        );
        assert_eq!(tr("SequentialMatching.overlap", "5", StageKind::Matching, i).unwrap().to, "pairing.overlap");
        let c = tr("ImageReader.single_camera", "1", StageKind::Features, i).unwrap();
        assert_eq!((c.to.as_str(), c.value.as_str()), ("camera_mode", "single"));
        assert_eq!(tr("database_path", "/db", StageKind::Mapping, i).unwrap().to, "database_path");
        // pycolmap's own names pass as they are.
        let t = tr("mapping.mapper.init_min_num_inliers", "50", StageKind::Mapping, i).unwrap();
        assert_eq!((t.to.as_str(), t.note), ("mapping.mapper.init_min_num_inliers", None));
        // The global mapper keeps a fixed camera through its own bundle adjustment.
        let g = tr("Mapper.ba_refine_focal_length", "0", StageKind::Mapping, MapperKind::Global).unwrap();
        assert_eq!(g.to, "mapping.mapper.bundle_adjustment.refine_focal_length");
        let e = tr("Mapper.ba_global_images_ratio", "1.4", StageKind::Mapping, MapperKind::Global).unwrap_err();
        assert!(e.to_string().contains("global mapper"), "{e}");
    }

    #[test]
    fn unknown_names_and_bad_values_are_named() {
        let i = MapperKind::Incremental;
        let e = tr("Mapper.ba_globl_frames_ratio", "1.4", StageKind::Mapping, i).unwrap_err().to_string();
        assert!(
            e.contains("`Mapper.ba_globl_frames_ratio`") && e.contains("did you mean `mapping.ba_global_frames_ratio`"),
            "{e}"
        );
        let e = tr("SiftExtraction.max_num_features", "x", StageKind::Features, i).unwrap_err().to_string();
        assert!(e.contains("\"x\" is not a int"), "{e}");
        let e = tr("Mapper.image_selection_method", "BEST", StageKind::Mapping, i).unwrap_err().to_string();
        assert!(e.contains("one of MIN_UNCERTAINTY"), "{e}");
        tr("Mapper.image_selection_method", "MAX_VISIBLE_POINTS_NUM", StageKind::Mapping, i).unwrap();
        // A mapper option in the matcher's table is not silently moved.
        assert!(tr("Mapper.ba_global_frames_ratio", "1", StageKind::Matching, i).is_err());
    }
}
