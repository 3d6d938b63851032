//! Unit tests of `manifest.rs`.

use super::*;

fn parse_toml(s: &str) -> Result<Manifest, ManifestError> {
    Manifest::parse(s, false, Path::new("/data/m.toml"))
}

#[test]
fn misspelled_choices_fail_when_the_manifest_is_read_not_when_the_stage_runs() {
    for (field, bad) in [
        ("matcher", "sequentail"),
        ("register_method", "sim"),
        ("query_frame", "final"),
        ("depth_source", "lidar"),
        ("convention", "ego"),
    ] {
        let text = format!("[[clip]]\nid = \"a\"\nimages = \"f\"\n{field} = \"{bad}\"\n");
        let e = parse_toml(&text).unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("unknown variant"), "{field}: {e}");
    }
    let ok = parse_toml(
        "[[clip]]\nid = \"a\"\nimages = \"f\"\nregister_method = \"rigid-rotavg\"\nquery_frame = \"median\"\n",
    )
    .unwrap();
    assert_eq!(ok.clips[0].register_method, Some(Method::RigidRotavg));
    assert_eq!(ok.clips[0].query_frame, Some(FrameChoice::Median));
}

#[test]
fn toml_with_defaults_and_stage_inference() {
    let m = parse_toml(
        r#"
out = "runs"
[defaults]
profile = "fast"
reference = "ref.json"
[[clip]]
id = "a"
images = "a/images"
[[clip]]
id = "b"
video = "/abs/b.mp4"
profile = "egoloc"
annotations = "ann.json"
tracks = "t.json"
intrinsics = "i.json"
camera_params = [1.0, 2.5, 3]
"#,
    )
    .unwrap();
    assert_eq!(m.out.as_deref(), Some(Path::new("/data/runs")));
    assert_eq!(m.clips[0].input, ClipInput::Images("/data/a/images".into()));
    assert_eq!(m.clips[0].profile, "fast");
    assert_eq!(m.clips[0].stages, vec![Stage::Reconstruct, Stage::Register]);
    assert_eq!(m.clips[1].input, ClipInput::Video("/abs/b.mp4".into()));
    assert_eq!(m.clips[1].profile, "egoloc");
    assert_eq!(m.clips[1].stages, Stage::ALL.to_vec());
    assert_eq!(m.clips[1].camera_params.as_deref(), Some("1,2.5,3"));
    assert_eq!(m.clips[1].reference.as_deref(), Some(Path::new("/data/ref.json")));
}

#[test]
fn engine_from_defaults_or_clip_and_bad_names_refused() {
    let m = parse_toml(
        "[defaults]\nengine = 'pycolmap'\n[[clip]]\nid='a'\nimages='a'\n[[clip]]\nid='b'\nimages='b'\nengine='colmap'\n",
    )
    .unwrap();
    assert_eq!(m.clips[0].engine, crate::engine::Engine::Pycolmap);
    assert_eq!(m.clips[1].engine, crate::engine::Engine::Colmap);
    let e = parse_toml("[[clip]]\nid='a'\nimages='a'\nengine='glomap'\n").unwrap_err().to_string();
    assert!(e.contains("glomap"), "{e}");
}

#[test]
fn json_same_as_toml() {
    let j = Manifest::parse(
        r#"{"clips":[{"id":"a","images":"a/images","profile":"fast","stages":["reconstruct"]}]}"#,
        true,
        Path::new("/data/m.json"),
    )
    .unwrap();
    let t = Manifest::parse(
        "[[clips]]\nid='a'\nimages='a/images'\nprofile='fast'\nstages=['reconstruct']\n",
        false,
        Path::new("/data/m.json"),
    )
    .unwrap();
    assert_eq!(j, t);
}

#[test]
fn errors_name_the_clip_and_field() {
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nvidoe='y'\n").unwrap_err().to_string();
    assert!(e.contains("vidoe") && e.contains("m.toml"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\n").unwrap_err().to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("`video` or `images`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\n[[clip]]\nid='a'\nimages='y'\n").unwrap_err().to_string();
    assert!(e.contains("duplicate id `a`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a/b'\nimages='x'\n").unwrap_err().to_string();
    assert!(e.contains("contains `/`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nstages=['reconstruct','localize']\n").unwrap_err().to_string();
    assert!(e.contains("position 1"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nstages=['reconstruct','register']\n").unwrap_err().to_string();
    assert!(e.contains("stage `register` needs `reference`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\ndepth_anchor=true\n").unwrap_err().to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("`depth_anchor = true` needs `depth`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nstages=['mapping']\n").unwrap_err().to_string();
    assert!(e.contains("mapping"), "{e}");
    let e = parse_toml("").unwrap_err().to_string();
    assert!(e.contains("no clips"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nscna='s'\n").unwrap_err().to_string();
    assert!(e.contains("scna") && e.contains("m.toml"), "{e}");
    let e = Manifest::parse("{\"clips\": [", true, Path::new("m.json")).unwrap_err().to_string();
    assert!(e.contains("not valid JSON"), "{e}");
    let e = Manifest::load(Path::new("/nonexistent/m.toml")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/m.toml"), "{e}");
}

#[test]
fn scan_and_ground_truth() {
    let m = parse_toml(
        r#"
[defaults]
intrinsics = "ego4d/scan_to_intrinsics.json"
[[clip]]
id = "a"
images = "a/images"
scan = "unict_Baker_32"
ground_truth = "a/gt/sparse/0"
[[clip]]
id = "b"
images = "b/images"
"#,
    )
    .unwrap();
    let a = &m.clips[0];
    assert_eq!(a.scan.as_deref(), Some("unict_Baker_32"));
    assert_eq!(a.intrinsics.as_deref(), Some(Path::new("/data/ego4d/scan_to_intrinsics.json")));
    assert_eq!(a.ground_truth.as_deref(), Some(Path::new("/data/a/gt/sparse/0")));
    assert_eq!((m.clips[1].scan.as_ref(), m.clips[1].ground_truth.as_ref()), (None, None));
    // The scan in `defaults` applies to every clip, like any other key.
    let m = parse_toml("[defaults]\nscan='s'\nintrinsics='i.json'\n[[clip]]\nid='a'\nimages='x'\n").unwrap();
    assert_eq!(m.clips[0].scan.as_deref(), Some("s"));

    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nscan='s'\n").unwrap_err().to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("needs an `intrinsics` file") && e.contains("m.toml"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nscan='s'\nintrinsics='i.json'\ncamera_params=[1,2,3,0,0]\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("`camera_params` or `scan`"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nscan='s'\nintrinsics='i.json'\ncamera_model='PINHOLE'\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("PINHOLE") && e.contains("contradicts"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nscan=''\nintrinsics='i.json'\n").unwrap_err().to_string();
    assert!(e.contains("`scan` is empty"), "{e}");
    // RADIAL_FISHEYE spelled out agrees with the scan's camera.
    parse_toml("[[clip]]\nid='a'\nimages='x'\nscan='s'\nintrinsics='i.json'\ncamera_model='radial_fisheye'\n").unwrap();
}

#[test]
fn chunking_keys_from_defaults_or_clip_and_bad_numbers_refused() {
    let m = parse_toml(
        "[defaults]\nchunk_frames = 120\n[[clip]]\nid='a'\nimages='x'\nchunk_overlap = 20\nparallel_chunks = 3\nchunk_stride = 2\n[[clip]]\nid='b'\nimages='y'\nchunk_frames = 0\n",
    )
    .unwrap();
    let c = &m.clips[0];
    assert_eq!((c.chunk_frames, c.chunk_overlap, c.parallel_chunks), (Some(120), Some(20), Some(3)));
    assert_eq!((c.chunk_stride, m.clips[1].chunk_stride), (Some(2), None));
    assert_eq!((m.clips[1].chunk_frames, m.clips[1].chunk_overlap), (Some(0), None));
    for (bad, needle) in [
        ("chunk_frames = 5", "`chunk_frames` 5 is too small"),
        ("chunk_overlap = 0", "`chunk_overlap` must be at least 1"),
        ("parallel_chunks = 0", "`parallel_chunks` must be at least 1"),
        ("chunk_stride = 0", "`chunk_stride` 0 must be between 1 and 8"),
        ("chunk_stride = 9", "`chunk_stride` 9 must be between 1 and 8"),
        ("chunk_frames = 40\nchunk_overlap = 30", "`chunk_overlap` 30 must be at most half of `chunk_frames` 40"),
        ("chunk_frames = -1", "chunk_frames"),
    ] {
        let e = parse_toml(&format!("[[clip]]\nid='a'\nimages='x'\n{bad}\n")).unwrap_err().to_string();
        assert!(e.contains(needle) && e.contains("m.toml"), "{bad}: {e}");
    }
}

#[test]
fn exact_matching_reaches_the_clip_and_refuses_a_vocabulary_tree() {
    let m = parse_toml("[defaults]\nexact_matching = true\n[[clip]]\nid='a'\nimages='x'\n[[clip]]\nid='b'\nimages='y'\nexact_matching = false\n")
        .unwrap();
    assert_eq!((m.clips[0].exact_matching, m.clips[1].exact_matching), (Some(true), Some(false)));
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nexact_matching = true\nvocab_tree='t.bin'\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("`exact_matching` has no vocabulary-tree"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nexact_matching = 1\n").unwrap_err().to_string();
    assert!(e.contains("exact_matching") && e.contains("m.toml"), "{e}");
}

#[test]
fn loop_pairs_and_vocab_tree() {
    let m = parse_toml(
        "[defaults]\nloop_pairs = 3\n[[clip]]\nid='a'\nimages='x'\n[[clip]]\nid='b'\nimages='y'\nloop_pairs = 0\nvocab_tree = 'trees/t.bin'\n",
    )
    .unwrap();
    assert_eq!((m.clips[0].loop_pairs, m.clips[0].vocab_tree.as_ref()), (Some(3), None));
    // 0 in a clip overrides the defaults' 3 (and a profile's `loop_pairs` in reconstruct).
    assert_eq!(m.clips[1].loop_pairs, Some(0));
    assert_eq!(m.clips[1].vocab_tree.as_deref(), Some(Path::new("/data/trees/t.bin")));
    let m = parse_toml("[[clip]]\nid='a'\nimages='x'\n").unwrap();
    assert_eq!((m.clips[0].loop_pairs, m.clips[0].vocab_tree.as_ref()), (None, None));

    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nloop_pairs = 101\n").unwrap_err().to_string();
    assert!(e.contains("clip 0 (`a`)") && e.contains("`loop_pairs`") && e.contains("101"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nloop_pairs = -1\n").unwrap_err().to_string();
    assert!(e.contains("loop_pairs") && e.contains("m.toml"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nloop_pairs = 'three'\n").unwrap_err().to_string();
    assert!(e.contains("loop_pairs") && e.contains("m.toml"), "{e}");
    let e = parse_toml("[[clip]]\nid='a'\nimages='x'\nloop_pair = 3\n").unwrap_err().to_string();
    assert!(e.contains("loop_pair") && e.contains("unknown field"), "{e}");
    let e =
        parse_toml("[[clip]]\nid='a'\nimages='x'\nmatcher='exhaustive'\nvocab_tree='t.bin'\n").unwrap_err().to_string();
    assert!(e.contains("`vocab_tree` is for the sequential matcher"), "{e}");
    let j = Manifest::parse(
        r#"{"clips":[{"id":"a","images":"x","loop_pairs":2,"vocab_tree":"/t.bin"}]}"#,
        true,
        Path::new("/data/m.json"),
    )
    .unwrap();
    assert_eq!((j.clips[0].loop_pairs, j.clips[0].vocab_tree.as_deref()), (Some(2), Some(Path::new("/t.bin"))));
}
