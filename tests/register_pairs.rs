//! `register --fill-gaps --database`: frames inside fast head turns posed from verified image
//! pairs, with the real pycolmap 4.2.1 (one thread, so the reconstruction repeats) on a
//! 140-frame `synth --preset hard --fast-turns 4` clip: the pairs pose frames that
//! interpolation leaves (gaps longer than `N`), each within 3° and 15 cm of the truth, marked
//! as interpolated in every output, and nothing else changes.
//!
//! Skipped without COLMAP or pycolmap unless `VQ3D_REQUIRE_COLMAP=1`.

mod common;

use std::path::Path;

use serde_json::Value;
use vq3d_colmap::poses::{INTERPOLATED, PoseTable};
use vq3d_colmap::register::gaps::DEFAULT_FILL_GAPS;

fn register(clip: &Path, ws: &Path, out: &Path, database: bool) -> Value {
    let mut args: Vec<String> = ["register", "--model"].map(String::from).to_vec();
    args.extend([ws.join("sparse").display().to_string(), "--reference".into()]);
    args.extend([clip.join("baseline").display().to_string(), "--frames".into()]);
    args.extend([ws.join("frames.json").display().to_string(), "--out".into(), out.display().to_string()]);
    args.extend(["--fill-gaps".into(), "--json".into()]);
    if database {
        args.extend(["--database".into(), ws.join("database.db").display().to_string()]);
    }
    serde_json::from_str(&common::run_ok(args)).unwrap()
}

#[test]
fn frames_of_fast_turns_get_poses_from_verified_pairs() {
    if !common::require_colmap("frames_of_fast_turns_get_poses_from_verified_pairs") {
        return;
    }
    let Some(py) = common::require_pycolmap("frames_of_fast_turns_get_poses_from_verified_pairs") else { return };
    let (clip, ws) = common::turns140_pycolmap(&py);
    let tmp = tempfile::tempdir().unwrap();
    let (plain, paired) = (tmp.path().join("plain"), tmp.path().join("paired"));
    let r_plain = register(&clip, &ws, &plain, false);
    let r_paired = register(&clip, &ws, &paired, true);
    let from_pairs = r_paired["gaps"]["from_pairs"].as_u64().unwrap();
    eprintln!(
        "turns140: {} frames posed by interpolation alone, {from_pairs} more from pairs",
        r_plain["frames_posed"]
    );
    assert_eq!(r_plain["gaps"]["from_pairs"], 0, "no database, no pairs");
    assert!(from_pairs >= 1, "no frame posed from a pair: {}", r_paired["gaps"]);
    assert_eq!(r_paired["frames_posed"].as_u64().unwrap(), r_plain["frames_posed"].as_u64().unwrap() + from_pairs);

    let (before, after) = (
        PoseTable::read_any(&plain.join("poses.json"), None).unwrap(),
        PoseTable::read_any(&paired.join("poses.json"), None).unwrap(),
    );
    let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None).unwrap();
    let npy = PoseTable::read_any(&paired, None).unwrap();
    let mut new = 0;
    for f in 0..after.len() {
        match (before.get(f), after.get(f)) {
            (Some(a), Some(b)) => assert_eq!(a, b, "frame {f} changed"),
            (None, Some(b)) => {
                new += 1;
                assert_eq!(b.source, INTERPOLATED, "frame {f}");
                let gap = after.gap_of(f).unwrap();
                assert!(gap > DEFAULT_FILL_GAPS, "frame {f}: a pair frame in a gap of {gap}");
                assert_eq!(npy.gap_of(f), Some(gap), "frame {f}: the npy outputs flag it");
                let t = truth.pose(f, false).unwrap();
                let rot =
                    vq3d_colmap::geometry::rotation_angle_deg(&(t.rotation * b.cam_from_world.rotation.inverse()));
                let centre = (t.center() - b.cam_from_world.center()).norm();
                eprintln!("frame {f}: gap {gap}, rotation error {rot:.2}°, centre error {centre:.3} m");
                assert!(rot <= 3.0 && centre <= 0.15, "frame {f}: {rot:.2}°, {centre:.3} m off the truth");
            }
            (Some(_), None) => panic!("frame {f} lost its pose"),
            (None, None) => {}
        }
    }
    assert_eq!(new as u64, from_pairs);
}
