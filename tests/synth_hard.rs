//! `synth --revisits` and `synth --preset hard` (with `--depth-error`): what the clip says it
//! holds is what is rendered (no COLMAP), and with real COLMAP 3.8 and the `egoloc` profile a
//! small hard clip registers between 50% and 90% of its frames — the window the preset was
//! calibrated for (docs/synth.md).

mod common;

use std::path::{Path, PathBuf};

use serde_json::Value;

fn read_json(p: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

fn frames_of(v: &Value) -> Vec<usize> {
    v.as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as usize).collect()
}

fn npy_depth(clip: &Path, f: usize) -> Vec<f32> {
    let b = std::fs::read(clip.join(format!("depth/frame_{f:06}.npy"))).unwrap();
    npyz::NpyFile::new(&b[..]).unwrap().into_vec().unwrap()
}

#[test]
fn revisits_return_to_a_room_from_another_walk() {
    let clip = common::synth_clip(
        "revisits-small",
        &[
            "--frames",
            "90",
            "--width",
            "96",
            "--height",
            "72",
            "--seed",
            "4",
            "--breaks",
            "2",
            "--revisits",
            "--queries",
            "6",
        ],
    );
    let meta = read_json(&clip.join("clip.json"));
    assert_eq!(meta["part_rooms"], serde_json::json!([0, 1, 0]));
    assert_eq!(meta["scene"]["rooms"].as_array().unwrap().len(), 2, "two rooms for three visits");
    let gt = vq3d_colmap::poses::PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let rooms = meta["scene"]["rooms"].as_array().unwrap();
    let inside = |f: usize, r: usize| {
        let c = gt.pose(f, true).unwrap().center();
        let (lo, hi) = (&rooms[r]["min"], &rooms[r]["max"]);
        (0..2).all(|k| c[k] > lo[k].as_f64().unwrap() && c[k] < hi[k].as_f64().unwrap())
    };
    let mut centres = [Vec::new(), Vec::new(), Vec::new()];
    for f in 0..90 {
        match (meta["frame_part"][f].as_u64(), meta["frame_room"][f].as_u64()) {
            (Some(p), Some(r)) => {
                assert_eq!(r, [0, 1, 0][p as usize], "frame {f}");
                assert!(inside(f, r as usize), "frame {f} of part {p} is outside room {r}");
                centres[p as usize].push(gt.pose(f, true).unwrap().center());
            }
            (None, None) => {}
            other => panic!("frame {f}: part and room disagree: {other:?}"),
        }
    }
    // Another walk: the second visit does not retrace the first.
    let first = &centres[0];
    let far = centres[2].iter().filter(|c| first.iter().all(|d| (*c - d).norm() > 0.3)).count();
    assert!(
        far * 3 > centres[2].len(),
        "the return visit retraces the first: {far} of {} frames apart",
        centres[2].len()
    );
    // Queries asked on the way back have their track in the first visit of the same room.
    let cross: Vec<&Value> = meta["queries"].as_array().unwrap().iter().filter(|q| q["cross_visit"] == true).collect();
    assert_eq!(cross.len() as u64, meta["cross_visit_queries"].as_u64().unwrap());
    assert!(!cross.is_empty(), "no cross-visit query in {}", meta["queries"]);
    for q in cross {
        let (qf, tf) = (q["query_frame"].as_u64().unwrap() as usize, q["response_track"][1].as_u64().unwrap() as usize);
        assert_eq!(meta["frame_room"][qf], meta["frame_room"][tf], "{q}");
        assert_ne!(meta["frame_part"][qf], meta["frame_part"][tf], "{q}");
    }
    // Without breaks to come back through, --revisits is refused.
    let tmp = tempfile::tempdir().unwrap();
    let o = common::run_bin(["synth", "--out", tmp.path().join("x").to_str().unwrap(), "--revisits", "--breaks", "1"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--revisits"), "{}", String::from_utf8_lossy(&o.stderr));
}

fn hard_small() -> PathBuf {
    common::synth_clip(
        "hard-small",
        &["--frames", "100", "--width", "96", "--height", "72", "--seed", "5", "--preset", "hard"],
    )
}

#[test]
fn hard_preset_renders_what_clip_json_lists() {
    let clip = hard_small();
    let meta = read_json(&clip.join("clip.json"));
    let opts = &meta["options"];
    assert_eq!(opts["depth_error"], 1.0);
    let (turns, bare, occluded, blurred) = (
        frames_of(&meta["fast_turn_frames"]),
        frames_of(&meta["bare_frames"]),
        frames_of(&meta["occluded_frames"]),
        frames_of(&meta["blurred_frames"]),
    );
    assert!(!turns.is_empty() && !bare.is_empty() && !occluded.is_empty(), "{turns:?} {bare:?} {occluded:?}");
    for f in &turns {
        assert!(blurred.contains(f) || bare.contains(f), "fast-turn frame {f} not blurred");
    }
    let gains = meta["exposure_gains"].as_array().unwrap();
    assert!(gains.iter().any(|g| (g.as_f64().unwrap() - 1.0).abs() > 0.3), "no exposure jump");
    // A bare frame is one flat surface; a turn's frames turn fast.
    let d = npy_depth(&clip, bare[0]);
    assert!(d.iter().all(|&v| (v - d[0]).abs() < 0.05), "bare frame {} has scene depth", bare[0]);
    let gt = vq3d_colmap::poses::PoseTable::read_json(&clip.join("gt/poses.json")).unwrap();
    let fastest = turns
        .windows(2)
        .filter(|w| w[1] == w[0] + 1)
        .map(|w| {
            let (a, b) = (gt.pose(w[0], true).unwrap(), gt.pose(w[1], true).unwrap());
            vq3d_colmap::geometry::rotation_angle_deg(&(b.rotation * a.rotation.inverse()))
        })
        .fold(0.0, f64::max);
    assert!(fastest > 15.0, "fastest turn {fastest:.1}° per frame");
    // Occluded frames: the occluder is nearer than anything in the room.
    let f = occluded[occluded.len() / 2];
    let d = npy_depth(&clip, f);
    assert!(d.iter().any(|&v| v < 0.5), "occluded frame {f} has nothing within 0.5 m");
    // Predicted depth: each frame's scale bias is recorded and differs between frames.
    let bias = meta["depth_scale_bias"].as_array().unwrap();
    assert_eq!(bias.len(), 100);
    let b: Vec<f64> = bias.iter().map(|v| v.as_f64().unwrap()).collect();
    assert!(b.iter().all(|&s| (0.7..1.4).contains(&s)) && b.iter().any(|&s| (s - 1.0).abs() > 0.03), "{b:?}");
}

#[test]
fn depth_error_is_a_scale_bias_and_noise_on_the_true_depth() {
    let base = ["--frames", "6", "--width", "96", "--height", "72", "--seed", "8"];
    let exact = common::synth_clip("depth-exact", &base);
    let mut args = base.to_vec();
    args.extend(["--depth-error", "1"]);
    let noisy = common::synth_clip("depth-error1", &args);
    let meta = read_json(&noisy.join("clip.json"));
    // The images are the same clip; only depth differs.
    assert_eq!(
        std::fs::read(exact.join("images/frame_000003.jpg")).unwrap(),
        std::fs::read(noisy.join("images/frame_000003.jpg")).unwrap()
    );
    for f in 0..6 {
        let (t, p) = (npy_depth(&exact, f), npy_depth(&noisy, f));
        let s = meta["depth_scale_bias"][f].as_f64().unwrap() as f32;
        let mut ratios: Vec<f32> = t.iter().zip(&p).map(|(t, p)| p / t).collect();
        ratios.sort_by(f32::total_cmp);
        let median = ratios[ratios.len() / 2];
        assert!((median / s - 1.0).abs() < 0.02, "frame {f}: median ratio {median}, recorded scale {s}");
        assert!(ratios.iter().any(|r| (r / s - 1.0).abs() > 0.005), "frame {f}: no relative noise");
    }
}

#[test]
fn hard_preset_registers_between_half_and_nine_tenths_with_egoloc() {
    if !common::require_colmap("hard_preset_registers_between_half_and_nine_tenths_with_egoloc") {
        return;
    }
    let (_, ws) = common::hard100();
    let report = read_json(&ws.join("report.json"));
    let f = report["model"]["fraction_posed"].as_f64().unwrap();
    eprintln!(
        "synth --preset hard, 100 frames, egoloc: {:.1}% registered, sub-models {}",
        100.0 * f,
        report["model"]["sub_models"]
    );
    assert!((0.5..=0.9).contains(&f), "{:.1}% registered, outside the preset's 50-90% window", 100.0 * f);
}
