//! Unit tests of `plan.rs`.

use super::*;

#[test]
fn fingerprints_ignore_paths_and_threads_but_not_options() {
    let mk = |opts: &[(&str, &str)]| StageCommand {
        stage: "mapper".into(),
        command: "mapper".into(),
        options: opts.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect(),
        extra_args: vec![],
        progress: ProgressKind::None,
        total_images: 0,
    };
    let a = stage_fingerprint(
        "x",
        &mk(&[("database_path", "/a"), ("Mapper.num_threads", "1"), ("Mapper.ba_global_max_refinements", "3")]),
    );
    let b = stage_fingerprint("x", &mk(&[("Mapper.ba_global_max_refinements", "3"), ("database_path", "/b")]));
    let c = stage_fingerprint("x", &mk(&[("Mapper.ba_global_max_refinements", "2")]));
    let d = stage_fingerprint("y", &mk(&[("Mapper.ba_global_max_refinements", "3")]));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_ne!(a, d);
}

fn plan(opts: &ReconstructOptions, cuda: bool) -> StageOptions {
    let profile = Profile::load(&opts.profile).unwrap();
    let paths = Paths::new(Path::new("/ws"), opts);
    stage_options(opts, &profile, cuda, &paths, None).unwrap()
}

#[test]
fn the_plan_puts_paths_threads_camera_and_overrides_in_the_right_stages() {
    let opts = ReconstructOptions {
        images: Some("/frames".into()),
        profile: "egoloc".into(),
        camera_model: Some("pinhole".into()),
        threads: Some(3),
        max_image_size: Some(640),
        extra_options: vec![("mapper".into(), "Mapper.min_num_matches".into(), "20".into())],
        ..Default::default()
    };
    let p = plan(&opts, false);
    let get = |o: &[(String, String)], k: &str| get_option(o, k).map(str::to_string);
    assert_eq!(get(&p.feature_extractor, "database_path").as_deref(), Some("/ws/.staging/database.db"));
    assert_eq!(get(&p.feature_extractor, "image_path").as_deref(), Some("/frames"));
    assert_eq!(get(&p.feature_extractor, "ImageReader.camera_model").as_deref(), Some("PINHOLE"));
    assert_eq!(get(&p.feature_extractor, "SiftExtraction.max_image_size").as_deref(), Some("640"));
    assert_eq!(get(&p.feature_extractor, "SiftExtraction.use_gpu").as_deref(), Some("0"));
    assert_eq!(get(&p.matching, "SiftMatching.num_threads").as_deref(), Some("3"));
    // The mapper reads the committed database and writes into staging.
    assert_eq!(get(&p.mapper, "database_path").as_deref(), Some("/ws/database.db"));
    assert_eq!(get(&p.mapper, "output_path").as_deref(), Some("/ws/.staging/sparse"));
    assert_eq!(get(&p.mapper, "Mapper.min_num_matches").as_deref(), Some("20"));
    assert_eq!(get(&p.mapper, "Mapper.ba_global_max_refinements").as_deref(), Some("3"));
    assert_eq!(get(&p.feature_extractor, "Mapper.min_num_matches"), None);
    assert_eq!(p.matcher, Matcher::Sequential);
}

#[test]
fn fingerprints_chain_through_the_stages() {
    let opts = ReconstructOptions { images: Some("/frames".into()), ..Default::default() };
    let a = colmap_stages(Path::new("colmap"), plan(&opts, false), "in", 10);
    assert_eq!(a.iter().map(|p| p.name).collect::<Vec<_>>(), ["feature_extractor", "matcher", "mapper"]);
    let mut changed = plan(&opts, false);
    set_option(&mut changed.feature_extractor, "SiftExtraction.max_num_features", "100".to_string());
    let b = colmap_stages(Path::new("colmap"), changed, "in", 10);
    // A changed extraction option changes every later fingerprint too.
    for (x, y) in a.iter().zip(&b) {
        assert_ne!(x.fingerprint, y.fingerprint, "{}", x.name);
    }
    let c = colmap_stages(Path::new("/other/colmap"), plan(&opts, false), "in", 99);
    for (x, y) in a.iter().zip(&c) {
        assert_eq!(x.fingerprint, y.fingerprint, "the program path and frame count are not results");
    }
}

#[test]
fn loop_pairs_are_a_stage_between_matching_and_mapping_with_their_own_fingerprint() {
    let opts = ReconstructOptions { images: Some("/frames".into()), profile: "fast".into(), ..Default::default() };
    let none = colmap_stages(Path::new("colmap"), plan(&opts, false), "in", 10);
    let with = ReconstructOptions { loop_pairs: Some(3), ..opts.clone() };
    let p = plan(&with, false);
    let (lo, imp) = p.loops.clone().expect("loop stage planned");
    assert_eq!((lo.top_k, lo.window), (3, 5), "K from the flag, the window from the fast profile's overlap");
    let get = |k: &str| get_option(&imp, k).map(str::to_string);
    assert_eq!(get("match_type").as_deref(), Some("pairs"));
    assert_eq!(get("database_path").as_deref(), Some("/ws/.staging/database.db"));
    assert_eq!(get("match_list_path").as_deref(), Some("/ws/.staging/loop_pairs.txt"));
    assert_eq!(get("SiftMatching.max_num_matches").as_deref(), Some("4096"), "the profile's [matching]");
    assert_eq!(get("SequentialMatching.overlap"), None, "not the sequential matcher's options");
    let a = colmap_stages(Path::new("colmap"), p, "in", 10);
    let names: Vec<_> = a.iter().map(|p| p.name).collect();
    assert_eq!(names, ["feature_extractor", "matcher", "loop_pairs", "mapper"]);
    assert_eq!(a[2].cmd.command, "matches_importer");
    // Extraction and matching are the same stages as without loop pairs (reusable); the
    // mapper after them is not.
    assert_eq!(a[0].fingerprint, none[0].fingerprint);
    assert_eq!(a[1].fingerprint, none[1].fingerprint);
    assert_ne!(a[3].fingerprint, none[2].fingerprint);
    // Another K is another loop stage.
    let b = colmap_stages(
        Path::new("colmap"),
        plan(&ReconstructOptions { loop_pairs: Some(2), ..opts.clone() }, false),
        "in",
        10,
    );
    assert_ne!(a[2].fingerprint, b[2].fingerprint);
    // 0 turns them off, also against a profile asking for them.
    let d = tempfile::tempdir().unwrap();
    let prof = d.path().join("p.toml");
    std::fs::write(&prof, "description = \"\"\nmatcher = \"sequential\"\nloop_pairs = 4\n").unwrap();
    let from_profile = ReconstructOptions { profile: prof.display().to_string(), ..opts.clone() };
    assert_eq!(plan(&from_profile, false).loops.map(|l| l.0.top_k), Some(4));
    let off = ReconstructOptions { loop_pairs: Some(0), ..from_profile };
    assert!(plan(&off, false).loops.is_none());
}

#[test]
fn exact_matching_makes_the_matcher_a_raw_import_with_its_own_fingerprint() {
    let opts = ReconstructOptions {
        images: Some("/frames".into()),
        profile: "fast".into(),
        loop_pairs: Some(3),
        ..Default::default()
    };
    let colmap = colmap_stages(Path::new("colmap"), plan(&opts, false), "in", 10);
    let p = plan(&ReconstructOptions { exact_matching: true, ..opts.clone() }, false);
    let e = p.exact.clone().expect("exact plan");
    assert_eq!(e.rule, crate::matching::PairRule::Sequential { overlap: 5, quadratic: true }, "fast's overlap");
    assert_eq!(p.matching_command(), "matches_importer");
    let get = |o: &[(String, String)], k: &str| get_option(o, k).map(str::to_string);
    assert_eq!(get(&p.matching, "match_type").as_deref(), Some("raw"));
    assert_eq!(get(&p.matching, "match_list_path").as_deref(), Some("/ws/.staging/exact_matches.txt"));
    assert_eq!(get(&p.matching, "SiftMatching.max_num_matches").as_deref(), Some("4096"));
    assert!(p.matching.iter().all(|(k, _)| !k.starts_with("SequentialMatching.")), "{:?}", p.matching);
    // The loop candidates are matched exactly too, with the same window as before.
    let (lo, imp) = p.loops.clone().unwrap();
    assert_eq!(lo.window, 5);
    assert_eq!(get(&imp, "match_type").as_deref(), Some("raw"));
    assert_eq!(get(&imp, "match_list_path").as_deref(), Some("/ws/.staging/exact_matches.txt"));
    let exact = colmap_stages(Path::new("colmap"), p, "in", 10);
    assert_eq!(exact[1].cmd.command, "matches_importer");
    assert!(exact[1].exact.is_some() && exact[2].exact.is_some() && exact[3].exact.is_none());
    // Another database: every stage from the matcher on runs again.
    assert_eq!(exact[0].fingerprint, colmap[0].fingerprint);
    for i in 1..4 {
        assert_ne!(exact[i].fingerprint, colmap[i].fingerprint, "stage {}", exact[i].name);
    }
    // A vocabulary tree and exact matching do not go together.
    let tree = ReconstructOptions { exact_matching: true, vocab_tree: Some("/t.bin".into()), ..opts.clone() };
    let profile = Profile::load("fast").unwrap();
    let e = stage_options(&tree, &profile, false, &Paths::new(Path::new("/ws"), &tree), None).unwrap_err();
    assert!(e.to_string().contains("--exact-matching has no vocabulary-tree loop detection"), "{e}");
    // The profile key turns it on as the flag does.
    let d = tempfile::tempdir().unwrap();
    let prof = d.path().join("p.toml");
    std::fs::write(&prof, "description = \"\"\nmatcher = \"exhaustive\"\nexact_matching = true\n").unwrap();
    let from_profile = ReconstructOptions { profile: prof.display().to_string(), ..opts };
    assert_eq!(plan(&from_profile, false).exact.map(|e| e.rule), Some(crate::matching::PairRule::Exhaustive));
}

#[test]
fn loop_detection_without_a_tree_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let prof = d.path().join("p.toml");
    std::fs::write(
        &prof,
        "description = \"\"\nmatcher = \"sequential\"\n[sequential_matcher]\nSequentialMatching.loop_detection = 1\n",
    )
    .unwrap();
    let opts =
        ReconstructOptions { images: Some("/f".into()), profile: prof.display().to_string(), ..Default::default() };
    let profile = Profile::load(&opts.profile).unwrap();
    let e = stage_options(&opts, &profile, false, &Paths::new(Path::new("/ws"), &opts), None).unwrap_err();
    assert!(e.to_string().contains("needs a vocabulary tree"), "{e}");
}

#[test]
fn the_final_adjustment_follows_the_mappers_global_schedule_unless_told_otherwise() {
    let ba = |profile: &str, extra: &[(&str, &str)], text: Option<&str>| {
        let d = tempfile::tempdir().unwrap();
        let name = match text {
            Some(t) => {
                let p = d.path().join("p.toml");
                std::fs::write(&p, t).unwrap();
                p.display().to_string()
            }
            None => profile.to_string(),
        };
        let opts = ReconstructOptions {
            images: Some("/f".into()),
            profile: name,
            chunk_frames: Some(40),
            chunk_overlap: Some(10),
            extra_options: extra
                .iter()
                .map(|(k, v)| ("bundle_adjuster".into(), k.to_string(), v.to_string()))
                .collect(),
            ..Default::default()
        };
        let profile = Profile::load(&opts.profile).unwrap();
        let o = stage_options(&opts, &profile, false, &Paths::new(Path::new("/ws"), &opts), None).unwrap();
        o.chunking.expect("chunked").ba_options
    };
    let egoloc = ba("egoloc", &[], None);
    assert_eq!(get_option(&egoloc, "BundleAdjustment.max_num_iterations"), Some("30"));
    // A mapper without a global schedule: COLMAP 3.8's mapper default, not bundle_adjuster's 100.
    let plain = ba("colmap-default", &[], None);
    assert_eq!(get_option(&plain, "BundleAdjustment.max_num_iterations"), Some("50"));
    let table = "description = \"\"\nmatcher = \"sequential\"\n[mapper]\nMapper.ba_refine_focal_length = 0\n\
                 Mapper.ba_global_function_tolerance = 0.001\n[bundle_adjuster]\nBundleAdjustment.max_num_iterations = 12\n";
    let t = ba("", &[], Some(table));
    assert_eq!(get_option(&t, "BundleAdjustment.max_num_iterations"), Some("12"));
    assert_eq!(get_option(&t, "BundleAdjustment.function_tolerance"), Some("0.001"));
    assert_eq!(get_option(&t, "BundleAdjustment.refine_focal_length"), Some("0"));
    let cli = ba("", &[("BundleAdjustment.max_num_iterations", "7")], Some(table));
    assert_eq!(get_option(&cli, "BundleAdjustment.max_num_iterations"), Some("7"));
}

#[test]
fn retrieval_is_part_of_the_mapper_stage_and_of_its_fingerprint_only() {
    let opts = ReconstructOptions { images: Some("/frames".into()), profile: "egoloc".into(), ..Default::default() };
    let none = colmap_stages(Path::new("colmap"), plan(&opts, false), "in", 10);
    let with = ReconstructOptions { retrieve: Some(20), threads: Some(2), ..opts.clone() };
    let p = plan(&with, false);
    let r = p.retrieve.clone().expect("retrieval planned");
    assert_eq!((r.options.top_k, r.options.window), (20, 10), "K from the flag, the window from egoloc's overlap");
    let get = |o: &[(String, String)], k: &str| get_option(o, k).map(str::to_string);
    assert_eq!(get(&r.import, "database_path").as_deref(), Some("/ws/.staging/retrieve.db"));
    assert_eq!(get(&r.import, "match_list_path").as_deref(), Some("/ws/.staging/retrieve_pairs.txt"));
    assert_eq!(get(&r.import, "SiftMatching.num_threads").as_deref(), Some("2"));
    assert_eq!(get(&r.cli_mapper, "image_path").as_deref(), Some("/frames"), "the rounds triangulate from the images");
    let a = colmap_stages(Path::new("colmap"), p, "in", 10);
    let names: Vec<_> = a.iter().map(|p| p.name).collect();
    assert_eq!(names, ["feature_extractor", "matcher", "mapper"], "no stage of its own");
    assert!(a[2].retrieve.is_some() && a[1].retrieve.is_none());
    assert_eq!((&a[0].fingerprint, &a[1].fingerprint), (&none[0].fingerprint, &none[1].fingerprint));
    assert_ne!(a[2].fingerprint, none[2].fingerprint, "the mapper runs again");
    let b = colmap_stages(
        Path::new("colmap"),
        plan(&ReconstructOptions { retrieve: Some(10), ..with.clone() }, false),
        "in",
        10,
    );
    assert_ne!(a[2].fingerprint, b[2].fingerprint, "another K is another mapper stage");
    assert!(plan(&ReconstructOptions { retrieve: Some(0), ..opts.clone() }, false).retrieve.is_none(), "0 = off");
    // Exact matching would match the pairs with another matcher than the clip's: refused.
    let profile = Profile::load("egoloc").unwrap();
    let exact = ReconstructOptions { exact_matching: true, ..with };
    let e = stage_options(&exact, &profile, false, &Paths::new(Path::new("/ws"), &exact), None).unwrap_err();
    assert!(e.to_string().contains("--retrieve") && e.to_string().contains("--exact-matching"), "{e}");
}
