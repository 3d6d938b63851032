//! Options by version against the real option lists of both engines: COLMAP 3.8's own
//! `colmap <command> -h` (the Debian binary) and pycolmap 4.2.1's option structs (`todict()`,
//! through the driver's probe and, independently, a small Python check here).
//!
//! - every built-in profile's plan, as `reconstruct` builds it, passes the 3.8 binary's check
//!   (global: refused, naming the engine to use) and translates for pycolmap, each translated
//!   name resolving in pycolmap's own `todict()`;
//! - the rename table's 3.8 names are 3.8 options, and their new names are pycolmap's;
//! - newer names given to 3.8 come back as 3.8's; 3.13-only options are refused on 3.8 saying so;
//! - one misspelled option per engine is refused, naming it and the closest real option.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use vq3d_colmap::colmap::options_version::{self, MapperKind, OptionError, StageKind};
use vq3d_colmap::colmap::profile::{Matcher, Profile};
use vq3d_colmap::colmap::runner::{Colmap, RunnerError};
use vq3d_colmap::engine::pycolmap::Pycolmap;
use vq3d_colmap::pipeline::reconstruct::ReconstructOptions;
use vq3d_colmap::pipeline::reconstruct::plan::{Paths, StageOptions, stage_options};

fn plan_of(profile: &Profile) -> StageOptions {
    plan_for(profile, vq3d_colmap::engine::Engine::Colmap)
}

/// The stage options for `engine` (a profile's keyframe stride gives way on pycolmap).
fn plan_for(profile: &Profile, engine: vq3d_colmap::engine::Engine) -> StageOptions {
    let opts = ReconstructOptions {
        images: Some("/frames".into()),
        profile: profile.name.clone(),
        camera_model: Some("PINHOLE".into()),
        threads: Some(2),
        engine,
        ..Default::default()
    };
    stage_options(&opts, profile, false, &Paths::new(Path::new("/ws"), &opts), None).unwrap()
}

/// Every dotted leaf of pycolmap's option structs, straight from `todict()` (not the driver).
const TODICT_PY: &str = r#"
import json, pycolmap
def flat(d, p, out):
    for k, v in d.items():
        n = f"{p}.{k}"
        if isinstance(v, dict):
            flat(v, n, out)
        else:
            out.append(n)
out = []
for g, o in [("reader", pycolmap.ImageReaderOptions()), ("extraction", pycolmap.FeatureExtractionOptions()),
             ("matching", pycolmap.FeatureMatchingOptions()), ("verification", pycolmap.TwoViewGeometryOptions()),
             ("pairing_sequential", pycolmap.SequentialPairingOptions()),
             ("pairing_exhaustive", pycolmap.ExhaustivePairingOptions()),
             ("mapping_incremental", pycolmap.IncrementalPipelineOptions()),
             ("mapping_global", pycolmap.GlobalPipelineOptions())]:
    flat(o.todict(), g, out)
print(json.dumps(out))
"#;

fn todict_leaves(py: &Path) -> BTreeSet<String> {
    let out = common::run_python(py, TODICT_PY, &[]);
    serde_json::from_str::<Vec<String>>(out.trim()).unwrap().into_iter().collect()
}

/// `pairing.overlap` → `pairing_sequential.overlap` (the group as the todict dump names it).
fn todict_name(path: &str, matcher: Matcher, mapper: MapperKind) -> String {
    let (g, rest) = path.split_once('.').unwrap();
    match g {
        "pairing" => {
            format!("pairing_{}.{rest}", if matcher == Matcher::Sequential { "sequential" } else { "exhaustive" })
        }
        "mapping" => format!("mapping_{}.{rest}", mapper.name()),
        _ => path.to_string(),
    }
}

#[tokio::test]
async fn every_builtin_profile_passes_colmap_38s_own_option_lists() {
    if !common::require_colmap("every_builtin_profile_passes_colmap_38") {
        return;
    }
    let mut colmap = Colmap::detect(Path::new("colmap")).await.unwrap();
    assert_eq!((colmap.version.major, colmap.version.minor), (3, 8), "{}", colmap.version.banner);
    for profile in Profile::builtins() {
        let plan = plan_of(&profile);
        if profile.mapper_type == MapperKind::Global {
            continue; // refused before COLMAP is asked (tests/reconstruct_pycolmap.rs)
        }
        for (command, list) in [
            ("feature_extractor", &plan.feature_extractor),
            (plan.matcher.command(), &plan.matching),
            ("mapper", &plan.mapper),
        ] {
            let (checked, notes) = colmap
                .prepare(command, list)
                .await
                .unwrap_or_else(|e| panic!("profile {}: colmap {command}: {e}", profile.name));
            assert_eq!(checked.len(), list.len());
            assert!(notes.is_empty(), "profile {} is written in 3.8's names: {notes:?}", profile.name);
        }
    }
}

#[tokio::test]
async fn renamed_and_newer_names_on_colmap_38() {
    if !common::require_colmap("renamed_and_newer_names_on_colmap_38") {
        return;
    }
    let mut colmap = Colmap::detect(Path::new("colmap")).await.unwrap();
    let mut all = BTreeSet::new();
    for c in ["feature_extractor", "sequential_matcher", "mapper", "bundle_adjuster"] {
        all.extend(colmap.options(c).await.unwrap().names.iter().cloned());
    }
    // The table's old names are real 3.8 options (a typo in the table would translate a valid
    // profile into an invalid command line).
    for (old, new, since) in options_version::RENAMED_OPTIONS {
        assert!(all.contains(*old), "{old} (renamed to {new} in {since:?}) is not a COLMAP 3.8 option");
        assert!(!all.contains(*new), "{new} is already a 3.8 option");
    }
    // Newer names come back as 3.8's, with a note saying so.
    let given = [
        ("mapper", "Mapper.ba_global_frames_ratio", "Mapper.ba_global_images_ratio"),
        ("mapper", "Mapper.snapshot_frames_freq", "Mapper.snapshot_images_freq"),
        ("sequential_matcher", "TwoViewGeometry.min_num_inliers", "SiftMatching.min_num_inliers"),
        ("sequential_matcher", "FeatureMatching.num_threads", "SiftMatching.num_threads"),
        ("feature_extractor", "FeatureExtraction.max_image_size", "SiftExtraction.max_image_size"),
    ];
    for (command, new, old) in given {
        let (checked, notes) = colmap.prepare(command, &[(new.to_string(), "1".to_string())]).await.unwrap();
        assert_eq!(checked[0].0, old);
        assert!(notes[0].contains("translated") && notes[0].contains("COLMAP 3.8"), "{notes:?}");
        assert_eq!(options_version::cli_name_for(new, 3, 8), old);
    }
    // A 3.13 option is refused on 3.8, saying it came later.
    let e = colmap.prepare("mapper", &[("Mapper.max_runtime_seconds".into(), "60".into())]).await.unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("`--Mapper.max_runtime_seconds`") && msg.contains("COLMAP 3.13"), "{msg}");
    // Misspelled: refused, naming it and the closest real option.
    let e = colmap
        .prepare("feature_extractor", &[("SiftExtraction.max_num_featurs".into(), "100".into())])
        .await
        .unwrap_err();
    assert!(matches!(e, RunnerError::UnknownOption { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains("`--SiftExtraction.max_num_featurs`")
            && msg.contains("COLMAP 3.8")
            && msg.contains("did you mean `--SiftExtraction.max_num_features`"),
        "{msg}"
    );
}

#[tokio::test]
async fn every_builtin_profile_translates_to_pycolmaps_own_options() {
    let Some(py) = common::require_pycolmap("every_builtin_profile_translates_to_pycolmap") else {
        return;
    };
    let engine = Pycolmap::detect(&py).await.unwrap();
    assert_eq!(engine.listing.version, "4.2.1");
    let leaves = todict_leaves(&py);
    // The probe lists exactly pycolmap's own todict() leaves.
    let probed: BTreeSet<String> =
        engine.listing.groups.iter().flat_map(|(g, m)| m.keys().map(move |k| format!("{g}.{k}"))).collect();
    assert_eq!(probed, leaves, "driver probe differs from todict()");

    for profile in Profile::builtins() {
        let mut plan = plan_for(&profile, vq3d_colmap::engine::Engine::Pycolmap);
        let matcher = plan.matcher;
        let cli_mapper = plan.mapper.clone();
        vq3d_colmap::pipeline::reconstruct::pycolmap_plan::translate(&engine, &mut plan, profile.mapper_type)
            .unwrap_or_else(|e| panic!("profile {}: {e}", profile.name));
        if let Some(c) = &plan.chunking {
            // Chunked mapping keeps the mapper's list in CLI names for its windows, and a
            // window's list (paths, threads, the shared camera's flags added) translates.
            assert_eq!(c.cli_mapper.as_ref(), Some(&cli_mapper), "profile {}", profile.name);
            let mut w = cli_mapper.clone();
            for (k, v) in [
                ("image_list_path", "/ws/chunks/001/image_list.txt"),
                ("Mapper.num_threads", "1"),
                ("Mapper.ba_refine_focal_length", "0"),
                ("Mapper.ba_refine_extra_params", "0"),
                ("Mapper.ba_refine_principal_point", "0"),
            ] {
                w.push((k.into(), v.into()));
            }
            let t = engine.translate_mapping(&w).unwrap_or_else(|e| panic!("profile {}: {e}", profile.name));
            for (name, _) in &t {
                if name.contains('.') {
                    let todict = todict_name(name, matcher, profile.mapper_type);
                    assert!(
                        leaves.contains(&todict),
                        "profile {}: window option {name} is not in todict()",
                        profile.name
                    );
                }
            }
        }
        for list in [&plan.feature_extractor, &plan.matching, &plan.mapper] {
            for (name, _) in list {
                if name.contains('.') {
                    let t = todict_name(name, matcher, profile.mapper_type);
                    assert!(leaves.contains(&t), "profile {}: {name} ({t}) is not in todict()", profile.name);
                } else {
                    let plain = [
                        "database_path",
                        "image_path",
                        "image_list_path",
                        "output_path",
                        "camera_mode",
                        "matcher",
                        "mapper",
                        "sequential_pairs",
                        "input_path",
                    ];
                    assert!(plain.contains(&name.as_str()), "profile {}: stray driver argument {name}", profile.name);
                }
            }
        }
        if profile.name == "egoloc" {
            let m: Vec<&str> = plan.mapper.iter().map(|(k, _)| k.as_str()).collect();
            for want in [
                "mapping.ba_global_frames_ratio",
                "mapping.ba_global_max_num_iterations",
                "mapping.ba_global_max_refinements",
                "mapping.ba_global_points_freq",
            ] {
                assert!(m.contains(&want), "egoloc in 4.x names: {want} missing from {m:?}");
            }
        }
    }
    // The rename table's new names exist in pycolmap, in the struct their section maps to.
    for (old, new, _) in options_version::RENAMED_OPTIONS {
        if old.starts_with("BundleAdjustment.") {
            // `bundle_adjuster`'s options: only chunked mapping runs it, and not on pycolmap.
            continue;
        }
        let stage = match old.split('.').next().unwrap() {
            "SiftExtraction" => StageKind::Features,
            "SiftMatching" => StageKind::Matching,
            _ => StageKind::Mapping,
        };
        for name in [old, new] {
            let value = if name.ends_with("use_gpu") || name.ends_with("guided_matching") { "0" } else { "1" };
            let t = options_version::to_pycolmap(name, value, stage, true, MapperKind::Incremental, &engine.listing)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(
                leaves.contains(&todict_name(&t.to, Matcher::Sequential, MapperKind::Incremental)),
                "{name} → {}",
                t.to
            );
        }
    }
    // Misspelled: refused, naming it and the closest real option.
    let e = options_version::to_pycolmap(
        "SequentialMatching.overlapp",
        "5",
        StageKind::Matching,
        true,
        MapperKind::Incremental,
        &engine.listing,
    )
    .unwrap_err();
    assert!(matches!(e, OptionError::Unknown { .. }));
    let msg = e.to_string();
    assert!(
        msg.contains("`SequentialMatching.overlapp`")
            && msg.contains("pycolmap 4.2.1")
            && msg.contains("did you mean `pairing.overlap`"),
        "{msg}"
    );
    // An incremental-mapper option under the global mapper is refused, naming the mapper.
    let mut plan = plan_for(&Profile::load("egoloc").unwrap(), vq3d_colmap::engine::Engine::Pycolmap);
    let e = vq3d_colmap::pipeline::reconstruct::pycolmap_plan::translate(&engine, &mut plan, MapperKind::Global)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`Mapper.ba_global_") && e.contains("global mapper"), "{e}");
    // A bad value is refused before anything runs, with the type pycolmap expects.
    let e = options_version::to_pycolmap(
        "Mapper.ba_global_max_refinements",
        "three",
        StageKind::Mapping,
        true,
        MapperKind::Incremental,
        &engine.listing,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("mapping.ba_global_max_refinements") && e.contains("not a int"), "{e}");
}
