//! `register --fill-gaps` and the reasons `localize` gives for the queries it cannot fully
//! answer, on synthetic hard clips:
//! - the interpolation error by gap length against the ground truth of a 240-frame
//!   `synth --preset hard --revisits` clip (the motion model's own error, docs/register.md; the
//!   default gap length comes from the hard VQ3D suite's registered models; no COLMAP);
//! - with the real COLMAP, on the 100-frame hard clip tests/synth_hard.rs reconstructs (the same
//!   cached workspace): one query set per frame, so QwP is the fraction of frames whose pose a
//!   query may use; gap filling raises it by exactly the interpolated frames, `--no-interpolated`
//!   takes them back, and every query without a full answer carries the reason the
//!   registration recorded for its frame, summed by `evaluate --per-clip`.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::{Value, json};
use vq3d_colmap::geometry::Rigid3;
use vq3d_colmap::poses::{INTERPOLATED, PoseTable, Unposed};
use vq3d_colmap::register::gaps::{DEFAULT_FILL_GAPS, GapEnds, GapMotion, error_by_gap_length};

/// The clip of the measurement in docs/register.md.
const HARD240: &[&str] = &[
    "--preset",
    "hard",
    "--revisits",
    "--breaks",
    "2",
    "--frames",
    "240",
    "--width",
    "320",
    "--height",
    "240",
    "--seed",
    "7",
];

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn interpolation_error_by_gap_length_on_a_hard_clip() {
    let clip = common::synth_clip("gaps-hard240-s7", HARD240);
    let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None).unwrap();
    assert_eq!(truth.num_posed(false), 240);
    let gaps: Vec<usize> = (1..=16).collect();
    let rows = error_by_gap_length(&truth, &gaps, 1, GapMotion::Cubic);
    let linear = error_by_gap_length(&truth, &gaps, 1, GapMotion::Linear);
    eprintln!(
        "| gap (frames) | frames | rotation median (°) | rotation p90 (°) | centre median (m) | centre p90 (m) | linear: rotation median, p90 (°) |"
    );
    for (r, l) in rows.iter().zip(&linear) {
        eprintln!(
            "| {} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {:.2}, {:.2} |",
            r.gap,
            r.frames,
            r.rotation_median_deg,
            r.rotation_p90_deg,
            r.center_median_m,
            r.center_p90_m,
            l.rotation_median_deg,
            l.rotation_p90_deg
        );
    }
    // The cubic motion (the default) keeps the velocity at both ends: on this path it is closer
    // than SLERP and a straight line at every gap length the default could take.
    for (r, l) in rows.iter().zip(&linear).take(8) {
        assert!(
            r.rotation_median_deg < l.rotation_median_deg && r.rotation_p90_deg < l.rotation_p90_deg,
            "gap {}: cubic {r:?}, linear {l:?}",
            r.gap
        );
        assert!(r.center_median_m < l.center_median_m, "gap {}: cubic {r:?}, linear {l:?}", r.gap);
    }
    let at = |g: usize| rows.iter().find(|r| r.gap == g).unwrap();
    // The default comes from the suite's registered models (gaps where COLMAP failed, at the
    // hazards); gaps cut anywhere out of the true path measure the motion model alone, which
    // must hold the default within 5° with room to spare, and grow with the gap.
    assert!(at(DEFAULT_FILL_GAPS).rotation_median_deg <= 5.0, "{:?}", at(DEFAULT_FILL_GAPS));
    assert!(at(1).rotation_median_deg < at(DEFAULT_FILL_GAPS).rotation_median_deg);
    assert!(at(16).rotation_median_deg > 5.0, "{:?}", at(16));
}

fn register(clip: &Path, ws: &Path, out: &Path, fill: bool) -> Value {
    let mut args: Vec<String> = [
        "register",
        "--model",
        ws.join("sparse").to_str().unwrap(),
        "--reference",
        clip.join("baseline").to_str().unwrap(),
        "--frames",
        ws.join("frames.json").to_str().unwrap(),
        "--num-frames",
        "100",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]
    .map(String::from)
    .to_vec();
    if fill {
        args.push("--fill-gaps".into());
    }
    serde_json::from_str(&common::run_ok(args)).unwrap()
}

/// The clip's annotations with each query set repeated once per frame as its query frame.
fn per_frame_queries(clip: &Path, out: &Path, frames: usize) {
    let mut a = read_json(&clip.join("annotations.json"));
    for v in a["videos"].as_array_mut().unwrap() {
        for c in v["clips"].as_array_mut().unwrap() {
            for an in c["annotations"].as_array_mut().unwrap() {
                let sets = an["query_sets"].as_object().unwrap().clone();
                let mut all = serde_json::Map::new();
                for (id, q) in sets {
                    for f in 0..frames {
                        let mut q = q.clone();
                        q["query_frame"] = json!(f);
                        all.insert(format!("{id}-{f}"), q);
                    }
                }
                an["query_sets"] = Value::Object(all);
            }
        }
    }
    std::fs::write(out, serde_json::to_string(&a).unwrap()).unwrap();
}

fn localize(clip: &Path, annotations: &Path, poses: &Path, out: &Path, extra: &[&str]) -> Value {
    let (tracks, depth, intr) = (clip.join("tracks.json"), clip.join("depth"), clip.join("intrinsics.json"));
    let mut args: Vec<&str> = vec![
        "localize",
        "--annotations",
        annotations.to_str().unwrap(),
        "--tracks",
        tracks.to_str().unwrap(),
        "--poses",
        poses.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
        "--intrinsics",
        intr.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend(extra);
    serde_json::from_str(&common::run_ok(args)).unwrap()
}

fn evaluate_per_clip(results: &Path) -> Value {
    serde_json::from_str(&common::run_ok(["evaluate", "--results", results.to_str().unwrap(), "--per-clip", "--json"]))
        .unwrap()
}

/// Every query set of a results file with its query frame.
fn query_sets(results: &Path) -> Vec<(usize, Value)> {
    let v = read_json(results);
    let mut out = Vec::new();
    for v in v["videos"].as_array().unwrap() {
        for c in v["clips"].as_array().unwrap() {
            for an in c["annotations"].as_array().unwrap() {
                for q in an["query_sets"].as_object().unwrap().values() {
                    out.push((q["query_frame"].as_u64().unwrap() as usize, q.clone()));
                }
            }
        }
    }
    out
}

fn reasons(q: &Value) -> Vec<String> {
    q["localize_reasons"].as_array().map_or_else(Vec::new, |a| a.iter().map(|r| r.as_str().unwrap().into()).collect())
}

fn code(u: Unposed) -> &'static str {
    match u {
        Unposed::Unregistered => "query_frame_unregistered",
        Unposed::SubmodelUnregistered => "query_frame_submodel_unregistered",
        Unposed::OutsideGaps => "query_frame_outside_gaps",
    }
}

/// Checks one localization against its poses: a query has a query-frame vector exactly when it
/// has an answer and its frame a usable pose, and a query frame without one names the reason
/// the registration recorded.
fn check_against_poses(results: &Path, poses: &PoseTable, use_interpolated: bool) {
    for (f, q) in query_sets(results) {
        let usable = poses.pose(f, true).is_some() && (use_interpolated || !poses.is_interpolated(f));
        let answered = q.get("pred_3d_vec_world").is_some_and(|v| !v.is_null());
        assert_eq!(q.get("pred_3d_vec").is_some(), answered && usable, "frame {f}: {q}");
        let r = reasons(&q);
        let expected = if usable {
            None
        } else if poses.is_interpolated(f) {
            Some("query_frame_interpolated_excluded")
        } else if poses.get(f).is_some() {
            Some("query_frame_pose_filtered")
        } else {
            Some(poses.unposed.get(&f).map_or("query_frame_unposed", |u| code(*u)))
        };
        assert_eq!(r.first().map(String::as_str), expected, "frame {f}: reasons {r:?}");
        assert_eq!(q.get("query_frame_pose_interpolated").is_some(), answered && usable && poses.is_interpolated(f));
    }
}

#[test]
fn gap_filling_raises_qwp_on_a_hard_clip_and_unanswered_queries_say_why() {
    if !common::require_colmap("gap_filling_raises_qwp_on_a_hard_clip_and_unanswered_queries_say_why") {
        return;
    }
    let (clip, ws) = common::hard100();
    let tmp = tempfile::tempdir().unwrap();
    let (plain, filled) = (tmp.path().join("plain"), tmp.path().join("filled"));
    let reg_plain = register(&clip, &ws, &plain, false);
    let reg_filled = register(&clip, &ws, &filled, true);
    let interpolated = reg_filled["frames_interpolated"].as_u64().unwrap() as usize;
    let gaps = &reg_filled["gaps"];
    eprintln!(
        "hard100: {} frames posed without gap filling, {} with ({} interpolated); gaps {gaps}",
        reg_plain["frames_posed"], reg_filled["frames_posed"], interpolated
    );
    assert_eq!(reg_plain["frames_interpolated"], 0);
    assert!(reg_plain.get("gaps").is_none());
    assert_eq!(gaps["max_gap"].as_u64().unwrap() as usize, DEFAULT_FILL_GAPS);
    assert!(interpolated > 0, "no gap of at most {DEFAULT_FILL_GAPS} frames inside a sub-model: {gaps}");
    assert_eq!(
        reg_filled["frames_posed"].as_u64().unwrap(),
        reg_plain["frames_posed"].as_u64().unwrap() + interpolated as u64
    );

    // The outputs agree on which frames are interpolated; real poses are the same as before.
    let poses_plain = PoseTable::read_any(&plain.join("poses.json"), None).unwrap();
    let poses = PoseTable::read_any(&filled.join("poses.json"), None).unwrap();
    let from_npy = PoseTable::read_any(&filled, None).unwrap();
    let from_egoloc = PoseTable::read_any(&filled.join("egoloc_poses.json"), None).unwrap();
    assert_eq!(poses.num_interpolated(), interpolated);
    assert_eq!(from_npy.interpolated_gap, poses.interpolated_gap);
    assert_eq!(from_egoloc.interpolated_gap, poses.interpolated_gap);
    assert!(!plain.join(vq3d_colmap::poses::NPY_INTERPOLATED).exists());
    for f in 0..100 {
        match (poses_plain.get(f), poses.get(f)) {
            (Some(a), Some(b)) => assert_eq!(a, b, "frame {f}: a real pose changed"),
            (None, Some(b)) => assert_eq!(b.source, INTERPOLATED),
            (Some(_), None) => panic!("frame {f} lost its pose"),
            (None, None) => assert!(poses.unposed.contains_key(&f), "frame {f}: no reason"),
        }
    }

    // The interpolated poses against the truth, by gap length.
    let truth = PoseTable::read_any(&clip.join("gt/poses.json"), None).unwrap();
    let mut by_gap: BTreeMap<usize, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for (&f, &g) in &poses.interpolated_gap {
        let (p, t) = (poses.pose(f, true).unwrap(), truth.pose(f, false).unwrap());
        let e = by_gap.entry(g).or_default();
        e.0.push(vq3d_colmap::geometry::rotation_angle_deg(&(t.rotation * p.rotation.inverse())));
        e.1.push((t.center() - p.center()).norm());
    }
    for (g, (r, c)) in &by_gap {
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        eprintln!("gap {g}: {} frames, rotation error max {:.2}°, centre error max {:.3} m", r.len(), max(r), max(c));
    }
    // A sanity check of the interpolation itself, where the ends are the nearest real poses and
    // both are their sub-model's (elsewhere an end may be a sub-model pose the table does not
    // hold: a frame the reference poses too, or a sub-model frame beyond reference frames).
    let real = |f: usize| poses.get(f).filter(|p| p.source != INTERPOLATED);
    // The neighbour beyond an end gives the cubic motion its velocity when it is a pose of the
    // same sub-model; a frame without a real pose gives none; anything else is ambiguous here.
    let neighbour = |f: Option<usize>, source: &str| -> Option<Option<Rigid3>> {
        match f.and_then(real) {
            None => Some(None),
            Some(p) if p.source == source => Some(Some(p.cam_from_world)),
            Some(_) => None,
        }
    };
    let checked = poses
        .interpolated_gap
        .iter()
        .filter_map(|(&f0, &gap)| {
            let a = (0..f0).rev().find(|&f| real(f).is_some())?;
            let b = (f0..100).find(|&f| real(f).is_some())?;
            let source = real(a)?.source.clone();
            let same = source == real(b)?.source && source.starts_with("submodel:");
            let ends = GapEnds {
                before: neighbour(a.checked_sub(1), &source)?,
                a: real(a)?.cam_from_world,
                b: real(b)?.cam_from_world,
                after: neighbour(Some(b + 1), &source)?,
                span: b - a,
            };
            (same && b - a - 1 == gap).then_some((f0, a, b, ends))
        })
        .inspect(|&(f0, a, b, ends)| {
            let t = (f0 - a) as f64 / (b - a) as f64;
            let mid = ends.at(GapMotion::Cubic, t);
            assert!(
                (mid.unwrap().to_matrix3x4() - poses.pose(f0, true).unwrap().to_matrix3x4()).norm() < 1e-9,
                "frame {f0}"
            );
        })
        .count();
    assert!(checked > 0, "no gap between two frames of one sub-model: {gaps}");

    // One query set per frame and query: QwP is the share of frames a query can use.
    let ann = tmp.path().join("annotations.json");
    per_frame_queries(&clip, &ann, 100);
    let (out_plain, out_filled, out_excl) =
        (tmp.path().join("plain.json"), tmp.path().join("filled.json"), tmp.path().join("excl.json"));
    let s_plain = localize(&clip, &ann, &plain.join("poses.json"), &out_plain, &[]);
    let s_filled = localize(&clip, &ann, &filled.join("poses.json"), &out_filled, &[]);
    let s_excl = localize(&clip, &ann, &filled.join("poses.json"), &out_excl, &["--no-interpolated"]);
    check_against_poses(&out_plain, &poses_plain, true);
    check_against_poses(&out_filled, &poses, true);
    check_against_poses(&out_excl, &poses, false);
    let (e_plain, e_filled, e_excl) =
        (evaluate_per_clip(&out_plain), evaluate_per_clip(&out_filled), evaluate_per_clip(&out_excl));
    let qwp = |e: &Value| e["qwp"].as_f64().unwrap();
    eprintln!(
        "QwP: {:.1}% without gap filling, {:.1}% with, {:.1}% with --no-interpolated; Succ {} → {}",
        qwp(&e_plain),
        qwp(&e_filled),
        qwp(&e_excl),
        e_plain["succ"],
        e_filled["succ"]
    );
    eprintln!("reasons without gap filling: {}", s_plain["reasons"]);
    eprintln!("reasons with gap filling:    {}", s_filled["reasons"]);
    let total = s_filled["total"].as_u64().unwrap() as f64;
    let answered_interp = s_filled["with_interpolated_query_pose"].as_u64().unwrap() as f64;
    assert!(answered_interp > 0.0);
    assert!(qwp(&e_filled) > qwp(&e_plain), "gap filling raised no QwP");
    assert!((qwp(&e_filled) - qwp(&e_plain) - 100.0 * answered_interp / total).abs() < 1e-9);
    assert!((qwp(&e_excl) - qwp(&e_plain)).abs() < 1e-9, "--no-interpolated must give back the plain QwP");
    let excluded = s_excl["reasons"]["query_frame_interpolated_excluded"].as_u64().unwrap();
    assert!(excluded >= answered_interp as u64);
    // `evaluate --per-clip` sums the same reasons `localize` counted.
    for (s, e) in [(&s_plain, &e_plain), (&s_filled, &e_filled), (&s_excl, &e_excl)] {
        let per_clip = e["per_clip"].as_array().unwrap();
        assert_eq!(per_clip.len(), 1);
        assert_eq!(per_clip[0]["unanswered_reasons"], s["reasons"]);
    }
    let outside = s_filled["reasons"]["query_frame_outside_gaps"].as_u64().unwrap_or(0);
    let unreg = s_plain["reasons"]["query_frame_unregistered"].as_u64().unwrap_or(0);
    assert!(outside > 0 || unreg == answered_interp as u64, "{}", s_filled["reasons"]);
}

#[test]
fn a_query_without_a_posed_track_frame_or_depth_says_so() {
    if !common::require_colmap("a_query_without_a_posed_track_frame_or_depth_says_so") {
        return;
    }
    let (clip, ws) = common::hard100();
    let tmp = tempfile::tempdir().unwrap();
    let reg = tmp.path().join("filled");
    register(&clip, &ws, &reg, true);
    let poses = PoseTable::read_any(&reg.join("poses.json"), None).unwrap();
    let real = |f: u64| poses.pose(f as usize, true).is_some() && !poses.is_interpolated(f as usize);
    // Track 0 keeps only its frames without any pose; track 2 loses its depth maps.
    let mut tracks = read_json(&clip.join("tracks.json"));
    let uids: Vec<String> =
        tracks["dataset_uids"].as_array().unwrap().iter().map(|u| u.as_str().unwrap().to_string()).collect();
    let t0 = &mut tracks["predicted_response_track"][0][0]["bboxes"];
    let unposed = |f: u64| poses.get(f as usize).is_none();
    let kept: Vec<Value> =
        t0.as_array().unwrap().iter().filter(|b| unposed(b["fno"].as_u64().unwrap())).cloned().collect();
    assert!(!kept.is_empty(), "every frame of track 0 is posed");
    let first_box = t0[0].clone();
    *t0 = Value::Array(kept);
    let no_depth: Vec<u64> = tracks["predicted_response_track"][2][0]["bboxes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["fno"].as_u64().unwrap())
        .collect();
    let clip2 = tmp.path().join("clip");
    std::fs::create_dir_all(clip2.join("depth")).unwrap();
    std::fs::write(clip2.join("tracks.json"), tracks.to_string()).unwrap();
    std::fs::copy(clip.join("intrinsics.json"), clip2.join("intrinsics.json")).unwrap();
    for e in std::fs::read_dir(clip.join("depth")).unwrap().flatten() {
        let name = e.file_name().into_string().unwrap();
        let f: u64 = name.trim_start_matches("frame_").split('.').next().unwrap().parse().unwrap();
        if !no_depth.contains(&f) {
            std::os::unix::fs::symlink(e.path(), clip2.join("depth").join(&name)).unwrap();
        }
    }
    let ann = tmp.path().join("annotations.json");
    per_frame_queries(&clip, &ann, 100);
    let out = tmp.path().join("results.json");
    let s = localize(&clip2, &ann, &reg.join("poses.json"), &out, &[]);
    eprintln!("reasons: {}", s["reasons"]);
    let per_query = query_sets(&out);
    let uid_of = |q: &Value| uids.iter().position(|u| q["dataset_uid"].as_str() == Some(u)).unwrap();
    for (f, q) in &per_query {
        let r = reasons(q);
        let track_reason = match uid_of(q) {
            0 => Some("no_posed_track_frame"),
            2 => Some("no_depth"),
            _ => None,
        };
        assert_eq!(r.iter().any(|x| !x.starts_with("query_frame_")), track_reason.is_some(), "frame {f}: {r:?}");
        if let Some(t) = track_reason {
            assert_eq!(r.last().map(String::as_str), Some(t), "frame {f}: {r:?}");
            assert!(q.get("pred_3d_vec_world").is_none_or(Value::is_null));
        }
        // The query frame's own reason comes first, whatever the track's.
        assert_eq!(r.iter().any(|x| x.starts_with("query_frame_")), poses.pose(*f, true).is_none(), "frame {f}: {r:?}");
    }
    assert_eq!(s["reasons"]["no_posed_track_frame"], 100);
    assert_eq!(s["reasons"]["no_depth"], 100);
    let e = evaluate_per_clip(&out);
    assert_eq!(e["per_clip"][0]["unanswered_reasons"], s["reasons"]);
    let text = common::run_ok(["evaluate", "--results", out.to_str().unwrap(), "--per-clip"]);
    assert!(text.contains("| no_depth | 100 |") && text.contains("| no_posed_track_frame | 100 |"), "{text}");

    // Track 0's boxes on interpolated frames only: it answers from their poses, flagged, and
    // `--no-interpolated` takes that back.
    let interp: Vec<u64> = poses.interpolated_gap.keys().map(|&f| f as u64).collect();
    assert!(!interp.is_empty() && interp.iter().all(|&f| !real(f)));
    tracks["predicted_response_track"][0][0]["bboxes"] = interp
        .iter()
        .map(|&f| {
            let mut b = first_box.clone();
            b["fno"] = json!(f);
            b
        })
        .collect();
    std::fs::write(clip2.join("tracks.json"), tracks.to_string()).unwrap();
    let out_interp = tmp.path().join("interp.json");
    let s = localize(&clip2, &ann, &reg.join("poses.json"), &out_interp, &[]);
    assert_eq!((s["reasons"].get("no_posed_track_frame"), &s["with_interpolated_track_pose"]), (None, &json!(100)));
    for (f, q) in query_sets(&out_interp).iter().filter(|(_, q)| uid_of(q) == 0) {
        assert_eq!(q["track_pose_interpolated"], json!(true), "frame {f}");
        let used: Vec<u64> = q["pred_frames"].as_array().unwrap().iter().map(|x| x.as_u64().unwrap()).collect();
        assert_eq!(used, [*interp.last().unwrap()], "frame {f}: the last interpolated track frame");
    }
    let out_excl = tmp.path().join("interp-excluded.json");
    let s = localize(&clip2, &ann, &reg.join("poses.json"), &out_excl, &["--no-interpolated"]);
    assert_eq!((&s["reasons"]["no_posed_track_frame"], &s["with_interpolated_track_pose"]), (&json!(100), &json!(0)));
}
