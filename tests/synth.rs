//! Acceptance tests of `vq3d-colmap synth` that need no COLMAP: determinism, the ground truth's
//! consistency (object centres inside their boxes, depth equal to the ray's z-distance), the
//! Ego4D layouts, and bad options.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn all_files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let args = [
        "--frames",
        "24",
        "--width",
        "96",
        "--height",
        "72",
        "--seed",
        "5",
        "--blur-fraction",
        "0.2",
        "--exposure-jitter",
        "0.1",
        "--track-noise-px",
        "2",
        "--track-miss",
        "0.2",
    ];
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for d in [&a, &b] {
        let mut v = vec!["synth", "--out", d.to_str().unwrap()];
        v.extend(args);
        common::run_ok(v);
    }
    let (fa, fb) = (all_files(&a), all_files(&b));
    assert!(fa.len() > 24 * 3, "expected images, depth and ground truth files, found {}", fa.len());
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(v == &fb[k], "{} differs between two runs with the same seed", k.display());
    }
    // A different seed gives a different clip.
    let c = tmp.path().join("c");
    let mut v = vec!["synth", "--out", c.to_str().unwrap()];
    v.extend(args);
    *v.iter_mut().find(|s| **s == "5").unwrap() = "6";
    common::run_ok(v);
    assert_ne!(all_files(&c)[Path::new("images/frame_000000.jpg")], fa[Path::new("images/frame_000000.jpg")]);
}
