//! Chunked mapping with the real COLMAP and the real binary: a 240-frame clip mapped in
//! windows of 80 overlapping by 20 merges into one model as good as the single mapper's on the
//! same database (and windows of every second frame, the others registered afterwards, into
//! models as good, and a window of those bent by hand mapped again over its other keyframes and
//! joined again); a clip with a break stays two models, neither spanning it; a run interrupted
//! during its second window resumes with the first reused; and the three cluster steps
//! (`--chunk-prepare`, `--only-chunk I` at the same time, `--chunk-merge`) give the model the
//! one-process run gives.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use vq3d_colmap::colmap::model::{read_sparse, write_model_bin};
use vq3d_colmap::pipeline::chunked::continuity::remove_images;
use vq3d_colmap::pipeline::chunked::merge::{keypoints_in_two_tracks, max_reprojection_error};
use vq3d_colmap::pipeline::reconstruct::ReconstructReport;

const CLIP240: &[&str] = &["--frames", "240", "--width", "320", "--height", "240", "--seed", "7"];
const CUT240: &[&str] = &["--chunk-frames", "80", "--chunk-overlap", "20"];
/// The 240-frame test's databases: exact matching, so that the same images give the same
/// database on every run and every machine with this COLMAP (see `src/matching`).
const EXACT: &[&str] = &["--exact-matching"];

/// `reconstruct` on a copy of `prepared` with `extra` arguments; returns (workspace, report).
fn run_on_copy(
    prepared: &Path,
    tmp: &Path,
    name: &str,
    images: &Path,
    gt: &Path,
    extra: &[&str],
) -> (PathBuf, ReconstructReport) {
    let ws = tmp.join(name);
    common::copy_dir(prepared, &ws);
    let mut a: Vec<String> =
        vec!["reconstruct".into(), "--engine".into(), "colmap".into(), "--images".into(), images.display().to_string()];
    a.extend(["--workspace".into(), ws.display().to_string(), "--profile".into(), "fast".into()]);
    a.extend(["--ground-truth".into(), gt.display().to_string(), "--no-progress".into()]);
    a.extend(extra.iter().map(|s| s.to_string()));
    common::run_ok(a);
    let r = ReconstructReport::read(&ws.join("report.json")).unwrap();
    (ws, r)
}

/// Frame index of `frame_000123.jpg`.
fn frame_index(name: &str) -> usize {
    name.trim_start_matches("frame_").trim_end_matches(".jpg").parse().unwrap()
}

#[test]
fn windows_of_80_merge_into_one_model_as_good_as_the_single_mapper() {
    if !common::require_colmap("chunked") {
        return;
    }
    let clip = common::synth_clip("chunk240", CLIP240);
    let images = clip.join("images");
    let gt = clip.join("gt/sparse/0");
    // One thread for features and exact matching: the database is then the same on every run
    // (COLMAP 3.8's own CPU matcher differs from run to run, and its SIFT differs in rows at
    // the image's bottom edge, which `reconstruct` zeroes). The windows map on one thread each
    // and the single mapper here too, so the models repeat as well.
    let prep =
        common::prepared("chunk240-prepared-t1-exact-report", &images, &[CUT240, &["--threads", "1"], EXACT].concat());
    let tmp = tempfile::tempdir().unwrap();
    let (_, single) = run_on_copy(&prep, tmp.path(), "single", &images, &gt, &[&["--threads", "1"], EXACT].concat());
    // Leftover registration off here: it is run below, on frames taken out of a window.
    let (ws, chunked) = run_on_copy(
        &prep,
        tmp.path(),
        "chunked",
        &images,
        &gt,
        &[CUT240, &["--no-register-leftovers"], EXACT].concat(),
    );
    // The stages before the mapper were reused: same database.
    for r in [&single, &chunked] {
        let matcher = r.stages.iter().find(|x| x.name == "matcher").unwrap();
        assert!(matcher.reused, "{matcher:?}");
        // A reused matcher still reports what exact matching did (kept with the database).
        let e = r.exact_matching.as_ref().expect("report.json's exact_matching with the matcher reused");
        assert!(e.pairs > 1000 && e.matches > 0, "{e:?}");
    }

    let c = chunked.chunked.as_ref().expect("report.json has `chunked`");
    assert_eq!(c.windows.len(), 4);
    // `--chunk-prepare` mapped window 0, whose camera the others keep.
    assert!(c.windows.iter().all(|w| w.frames >= 60) && c.windows[1..].iter().all(|w| !w.reused), "{c:#?}");
    let cam = c.camera.as_ref().expect("windows 1.. keep window 0's camera");
    assert_eq!((cam.window, cam.registered), (0, c.windows[0].registered));
    // The database's own camera row is back after the windows.
    let row = |ws: &Path| vq3d_colmap::colmap::database::read_camera(&ws.join("database.db"), cam.camera_id).unwrap();
    assert_eq!(row(&ws), row(&prep));
    assert_eq!(row(&ws).params, cam.original_params);
    for w in 1..4 {
        let log = std::fs::read_to_string(ws.join(format!("chunks/{w:03}/mapper.log"))).unwrap();
        // `# stage … pid N`, then the command line.
        let cmd = log.lines().nth(1).unwrap_or("");
        assert!(cmd.contains("--Mapper.ba_refine_focal_length 0"), "window {w}: {cmd}");
        // Over the window's own copy of its rows, deleted afterwards; no wait on a shared file.
        let own = ws.join(format!("chunks/{w:03}/window.db"));
        assert!(cmd.contains(&format!("--database_path {}", own.display())), "window {w}: {cmd}");
        assert!(!own.exists(), "window {w}: window.db left behind");
        assert!(!log.contains("database is locked"), "window {w}: {log}");
    }
    for w in c.windows.iter().filter(|w| w.remapped_without_jumps.is_some()) {
        eprintln!("window {} mapped again: {:?}", w.index, w.remapped_without_jumps);
    }
    let merge = c.merge.as_ref().unwrap();
    assert!(merge.edges.iter().filter(|e| e.accepted).count() >= 1, "{merge:#?}");
    let m = chunked.model.as_ref().unwrap();
    let s = single.model.as_ref().unwrap();
    eprintln!(
        "single: {}/{} in {} sub-model(s), mapper {:.1} s; chunked: {}/{} in {}, {:.1} s (windows {:.1} s, BA {:.1} s)",
        s.registered_total,
        s.num_frames,
        s.sub_models.len(),
        single.stages.iter().find(|x| x.name == "mapper").unwrap().wall_s,
        m.registered_total,
        m.num_frames,
        m.sub_models.len(),
        c.wall_s,
        c.windows_wall_s,
        c.final_ba_wall_s
    );
    // The issue asks for one merged model. With exact matching this clip's database is the
    // same on every run; on it the windows merge into 1 model at 0.070% of the path, where the
    // single mapper makes 2 (188 and 60 frames) at 1.87%. (Earlier, on databases of COLMAP's
    // own matcher, every clean build drew a new one: 1, 1, 1 and 2 models on four of them, and
    // 2 of 11 mergings over 0.5% of the path; docs/reconstruct.md.)
    assert_eq!(m.sub_models.len(), 1, "{merge:#?}");
    assert_eq!(c.final_ba.len(), m.sub_models.len(), "one bundle adjustment per merged model");
    assert!(m.fraction_posed >= s.fraction_posed - 0.01, "chunked {} vs single {}", m.fraction_posed, s.fraction_posed);
    let g = chunked.ground_truth.as_ref().unwrap();
    let frac = g.centre_rmse_fraction_of_path.unwrap();
    eprintln!(
        "centre RMSE: chunked {:.4} m ({:.3}% of the path), single {:.4} m",
        g.centre_rmse.unwrap(),
        100.0 * frac,
        single.ground_truth.as_ref().unwrap().centre_rmse.unwrap()
    );
    assert!(frac <= 0.005, "centre RMSE {:.3}% of the path", 100.0 * frac);

    // An ordinary COLMAP model: COLMAP reads it, and its tracks are consistent.
    let model_dir = ws.join("sparse/0");
    let out = Command::new("colmap").args(["model_analyzer", "--path"]).arg(&model_dir).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    let registered = text.lines().find(|l| l.contains("Registered images:")).expect("model_analyzer output");
    let first = m.sub_models.iter().find(|x| x.name == "0").expect("sub-model 0");
    assert!(registered.trim_end().ends_with(&first.registered.to_string()), "{registered}");
    for (name, model) in read_sparse(&ws.join("sparse")).unwrap() {
        assert_eq!(keypoints_in_two_tracks(&model), 0, "sub-model {name}");
        let worst = max_reprojection_error(&model).unwrap();
        assert!(worst <= 4.0, "sub-model {name}: an observation reprojects {worst:.2} px from its point");
    }
    leftover_frames_are_registered_into_the_merged_model(&ws, &images, &clip, &chunked);
    keyframe_windows_register_the_frames_between(&prep, tmp.path(), &images, &gt, &single);
}

/// `--chunk-stride 2`: the windows map keyframes only (every second frame where the frames
/// two apart share enough matches; 40 per window, so about the 80-frame span above), and the
/// frames between are registered afterwards into the merged models, as good as the single
/// mapper's count on the same database and within the RMSE bound.
fn keyframe_windows_register_the_frames_between(
    prep: &Path,
    tmp: &Path,
    images: &Path,
    gt: &Path,
    single: &ReconstructReport,
) {
    let extra = [&["--chunk-frames", "40", "--chunk-overlap", "10", "--chunk-stride", "2"], EXACT].concat();
    let (ws, r) = run_on_copy(prep, tmp, "stride2", images, gt, &extra);
    let c = r.chunked.as_ref().unwrap();
    assert_eq!(c.options.stride, 2);
    assert_eq!(c.windows.len(), 4, "{:#?}", c.windows);
    // Keyframes at most 2 apart (1 where frames two apart share under 100 inliers), and far
    // fewer than the frames: the windows map about half the clip.
    let mut mapped = std::collections::BTreeSet::new();
    for w in &c.windows {
        let list = std::fs::read_to_string(ws.join(format!("chunks/{:03}/image_list.txt", w.index))).unwrap();
        let frames: Vec<usize> = list.lines().map(frame_index).collect();
        assert!(frames.windows(2).all(|p| p[1] > p[0] && p[1] - p[0] <= 2), "window {}: {frames:?}", w.index);
        assert!(frames.iter().all(|f| (w.start..w.end).contains(f)), "window {}: {frames:?}", w.index);
        assert_eq!(frames.len(), w.frames);
        mapped.extend(frames);
    }
    eprintln!("stride 2: {} keyframes of 240", mapped.len());
    assert!(mapped.len() <= 150, "{} of 240 frames mapped in the windows", mapped.len());
    let candidates: usize = c.leftovers.iter().map(|l| l.candidates).sum();
    let registered: usize = c.leftovers.iter().map(|l| l.registered).sum();
    let m = r.model.as_ref().unwrap();
    let s = single.model.as_ref().unwrap();
    let g = r.ground_truth.as_ref().unwrap();
    eprintln!(
        "stride 2: {}/{} in {} sub-model(s), {:.1} s (windows {:.1} s, leftovers {registered} of {candidates} in {:.1} s, BA {:.1} s), centre RMSE {:.4} m ({:.3}%)",
        m.registered_total,
        m.num_frames,
        m.sub_models.len(),
        c.wall_s,
        c.windows_wall_s,
        c.leftovers.iter().map(|l| l.wall_s).sum::<f64>(),
        c.final_ba_wall_s,
        g.centre_rmse.unwrap(),
        100.0 * g.centre_rmse_fraction_of_path.unwrap()
    );
    assert!(
        candidates + mapped.len() >= 235,
        "the frames between keyframes are left to the leftovers: {candidates} candidates"
    );
    assert!(
        m.fraction_posed >= s.fraction_posed - 0.01,
        "stride 2 {} vs single {}",
        m.fraction_posed,
        s.fraction_posed
    );
    assert!(m.sub_models.len() <= 2, "{:#?}", c.merge);
    let frac = g.centre_rmse_fraction_of_path.unwrap();
    assert!(frac <= 0.005, "stride 2: centre RMSE {:.3}% of the path", 100.0 * frac);
    for (name, model) in read_sparse(&ws.join("sparse")).unwrap() {
        assert_eq!(keypoints_in_two_tracks(&model), 0, "stride 2, sub-model {name}");
        assert!(max_reprojection_error(&model).unwrap() <= 4.0, "stride 2, sub-model {name}");
    }
    a_bent_window_is_mapped_again_over_its_other_keyframes(&ws, images, gt, &r);
}

/// Window 1 of the stride-2 run bent by hand (the cameras of its later half turned 12° in
/// place, its points left where they are) is named by its reprojection error and mapped again
/// over its other keyframes (the real mapper), its own keyframes registered into that run by
/// PnP, so that it shares frames with windows 0 and 2 and the merge joins it again: as few
/// models, as many frames and within the RMSE bound, where the bent keyframe run kept would
/// sit apart (its edges see frames 12° off).
fn a_bent_window_is_mapped_again_over_its_other_keyframes(
    ws: &Path,
    images: &Path,
    gt: &Path,
    before: &ReconstructReport,
) {
    use nalgebra::{UnitQuaternion, Vector3};
    let window1 = ws.join("chunks/001/sparse");
    let w1 = &before.chunked.as_ref().unwrap().windows[1];
    let half = (w1.start + w1.end) / 2;
    let turn = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 12f64.to_radians());
    for (name, mut model) in read_sparse(&window1).unwrap() {
        for im in model.images.values_mut().filter(|im| frame_index(&im.name) >= half) {
            // cam_from_world turned in the camera's frame: the centre stays, the view turns.
            im.cam_from_world.rotation = turn * im.cam_from_world.rotation;
            im.cam_from_world.translation = turn * im.cam_from_world.translation;
        }
        write_model_bin(&model, &window1.join(&name)).unwrap();
    }
    // The mapper stage runs again (its output gone); every window is reused.
    std::fs::remove_dir_all(ws.join("sparse")).unwrap();
    let mut a: Vec<String> =
        vec!["reconstruct".into(), "--engine".into(), "colmap".into(), "--images".into(), images.display().to_string()];
    a.extend(["--workspace".into(), ws.display().to_string(), "--profile".into(), "fast".into()]);
    a.extend(["--ground-truth".into(), gt.display().to_string(), "--no-progress".into()]);
    a.extend(["--chunk-frames", "40", "--chunk-overlap", "10", "--chunk-stride", "2"].iter().map(|s| s.to_string()));
    a.extend(EXACT.iter().map(|s| s.to_string()));
    common::run_ok(a);
    let r = ReconstructReport::read(&ws.join("report.json")).unwrap();
    let c = r.chunked.as_ref().unwrap();
    assert!(c.windows.iter().all(|w| w.reused || w.other_keyframes || w.every_frame), "{:#?}", c.windows);
    eprintln!("bent window 1: other keyframes {:#?}, every frame {:#?}", c.other_keyframes, c.every_frame);
    let remap = c.other_keyframes.iter().find(|x| x.window == 1).expect("window 1 mapped over its other keyframes");
    assert!(!remap.pieces.is_empty(), "named by its reprojection error: {remap:#?}");
    assert!(remap.kept, "{remap:#?}");
    assert!(remap.run.other_keyframes && !remap.run.reused);
    // Its frames are the keyframes moved one frame on: none of window 1's keyframes.
    let keyframes: std::collections::BTreeSet<usize> =
        std::fs::read_to_string(ws.join("chunks/001/image_list.txt")).unwrap().lines().map(frame_index).collect();
    let other: Vec<usize> = std::fs::read_to_string(ws.join("chunks/001-other-keyframes/image_list.txt"))
        .unwrap()
        .lines()
        .map(frame_index)
        .collect();
    assert_eq!(other.len(), remap.run.frames);
    assert!(other.iter().all(|f| (w1.start..w1.end).contains(f)), "{other:?}");
    let shared = other.iter().filter(|f| keyframes.contains(f)).count();
    assert!(shared * 4 <= other.len(), "{shared} of {} other keyframes are keyframes too", other.len());
    // Its keyframes came in by PnP, so it shares frames with both neighbours again.
    assert!(remap.run.keyframes_registered_by_pnp >= 20, "{remap:#?}");
    let merge = c.merge.as_ref().unwrap();
    for n in ["0", "2"] {
        let joined = merge.edges.iter().any(|e| {
            let (a, b) = (e.a.split('/').next().unwrap(), e.b.split('/').next().unwrap());
            e.accepted && ((a == "1" && b == n) || (b == "1" && a == n))
        });
        assert!(joined, "no edge joins windows 1 and {n}: {:#?}", merge.edges);
    }
    let (m, b) = (r.model.as_ref().unwrap(), before.model.as_ref().unwrap());
    eprintln!(
        "bent window 1 mapped again: {}/{} in {} sub-model(s) (before the bend {} in {}), centre RMSE {:.3}% of the path",
        m.registered_total,
        m.num_frames,
        m.sub_models.len(),
        b.registered_total,
        b.sub_models.len(),
        100.0 * r.ground_truth.as_ref().unwrap().centre_rmse_fraction_of_path.unwrap()
    );
    assert!(m.sub_models.len() <= b.sub_models.len(), "{} models, {} before", m.sub_models.len(), b.sub_models.len());
    assert!(
        m.registered_total + 2 >= b.registered_total,
        "{} after, {} before",
        m.registered_total,
        b.registered_total
    );
    let frac = r.ground_truth.as_ref().unwrap().centre_rmse_fraction_of_path.unwrap();
    assert!(frac <= 0.005, "bent window 1 mapped again: centre RMSE {:.3}% of the path", 100.0 * frac);
    for (name, model) in read_sparse(&ws.join("sparse")).unwrap() {
        assert_eq!(keypoints_in_two_tracks(&model), 0, "sub-model {name}");
        assert!(max_reprojection_error(&model).unwrap() <= 4.0, "sub-model {name}");
    }
}

/// Frames 90-109 lie in window 1 alone: taken out of its sub-models, as if its mapper had not
/// registered them, the merge leaves them out, and leftover registration (on by default) puts
/// them back into the merged model where the truth has them. The windows are reused: only the
/// merge runs again, as the option is part of its fingerprint.
fn leftover_frames_are_registered_into_the_merged_model(
    ws: &Path,
    images: &Path,
    clip: &Path,
    before: &ReconstructReport,
) {
    let gap = 90..110;
    let window1 = ws.join("chunks/001/sparse");
    // The names taken out. A frame of the gap that window 1 did not hold (one it was mapped
    // again without, say) is a candidate too, and may come back with them.
    let mut taken = std::collections::BTreeSet::new();
    for (name, mut model) in read_sparse(&window1).unwrap() {
        let ids: Vec<u32> =
            model.images.values().filter(|im| gap.contains(&frame_index(&im.name))).map(|im| im.id).collect();
        taken.extend(ids.iter().map(|id| model.images[id].name.clone()));
        remove_images(&mut model, &ids);
        write_model_bin(&model, &window1.join(&name)).unwrap();
    }
    let removed = taken.len();
    assert!(removed >= 18, "window 1 registered only {removed} of frames 90-109: no test of leftovers");
    let mut a: Vec<String> =
        vec!["reconstruct".into(), "--engine".into(), "colmap".into(), "--images".into(), images.display().to_string()];
    a.extend(["--workspace".into(), ws.display().to_string(), "--profile".into(), "fast".into()]);
    a.extend(["--ground-truth".into(), clip.join("gt/sparse/0").display().to_string(), "--no-progress".into()]);
    a.extend(CUT240.iter().chain(EXACT).map(|s| s.to_string()));
    common::run_ok(a);
    let r = ReconstructReport::read(&ws.join("report.json")).unwrap();
    let c = r.chunked.as_ref().unwrap();
    assert!(c.windows.iter().all(|w| w.reused), "only the merge runs again: {:#?}", c.windows);
    let m = r.model.as_ref().unwrap();
    let b = before.model.as_ref().unwrap();
    let candidates: usize = c.leftovers.iter().map(|l| l.candidates).sum();
    let registered: usize = c.leftovers.iter().map(|l| l.registered).sum();
    eprintln!("leftovers: {:#?}", c.leftovers);
    assert!(candidates >= removed, "{removed} frames taken out, {candidates} candidates");
    assert!(c.leftovers.iter().all(|l| l.error.is_none()), "{:#?}", c.leftovers);
    // Every frame taken out comes back (the others the windows left out may too).
    let final_models = read_sparse(&ws.join("sparse")).unwrap();
    let back = final_models.iter().flat_map(|(_, m)| m.images.values()).filter(|im| taken.contains(&im.name)).count();
    assert_eq!(back, removed, "{registered} leftover frames registered");
    assert!(m.registered_total >= b.registered_total, "{} after, {} before", m.registered_total, b.registered_total);
    for (name, model) in &final_models {
        assert_eq!(keypoints_in_two_tracks(model), 0, "sub-model {name}");
        assert!(max_reprojection_error(model).unwrap() <= 4.0, "sub-model {name}");
    }
    // Where the truth has them: each within 1% of the path after the similarity of its
    // sub-model (the windows' own frames are 0.1-0.4% off overall).
    let csv_path = ws.join("leftovers.csv");
    common::run_ok(vec![
        "compare".into(),
        clip.join("gt/poses.json").display().to_string(),
        ws.join("sparse").display().to_string(),
        "--per-frame".into(),
        csv_path.display().to_string(),
    ]);
    let path_len = r.ground_truth.as_ref().unwrap().path_length;
    let mut rd = csv::Reader::from_path(&csv_path).unwrap();
    let h = rd.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let (name_c, err_c) = (col("name"), col("position_error"));
    let (mut seen, mut worst) = (0, 0.0f64);
    for row in rd.records() {
        let row = row.unwrap();
        if !taken.contains(&row[name_c]) || row[err_c].is_empty() {
            continue;
        }
        let e: f64 = row[err_c].parse().unwrap();
        assert!(
            e <= 0.01 * path_len,
            "{}: {e:.3} m from the truth ({:.2}% of the path)",
            &row[name_c],
            100.0 * e / path_len
        );
        seen += 1;
        worst = worst.max(e);
    }
    eprintln!("leftover frames: worst {worst:.4} m from the truth ({:.3}% of the path)", 100.0 * worst / path_len);
    assert_eq!(seen, removed, "compare matched {seen} of the {removed} frames");
    let frac = r.ground_truth.as_ref().unwrap().centre_rmse_fraction_of_path.unwrap();
    assert!(frac <= 0.005, "centre RMSE {:.3}% of the path after leftovers", 100.0 * frac);
}

#[test]
fn a_break_stays_two_models_an_interrupted_run_resumes_and_the_cluster_steps_agree() {
    if !common::require_colmap("chunked") {
        return;
    }
    let clip = common::synth_clip("chunk-break", common::CLIP_BREAK);
    let images = clip.join("images");
    let gt = clip.join("gt/sparse/0");
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(clip.join("clip.json")).unwrap()).unwrap();
    let (b0, b1) = (meta["breaks"][0][0].as_u64().unwrap() as usize, meta["breaks"][0][1].as_u64().unwrap() as usize);
    let prep = common::prepared("chunk-break-prepared-cam", &images, common::CUT_BREAK);
    let tmp = tempfile::tempdir().unwrap();

    // Uninterrupted.
    let (ws, full) = run_on_copy(&prep, tmp.path(), "full", &images, &gt, common::CUT_BREAK);
    let m = full.model.as_ref().unwrap();
    assert!(m.sub_models.len() >= 2, "the break should leave two models: {:#?}", full.chunked);
    for (name, sub) in read_sparse(&ws.join("sparse")).unwrap() {
        let idx: Vec<usize> = sub.images.values().map(|im| frame_index(&im.name)).collect();
        let before = idx.iter().any(|&i| i < b0);
        let after = idx.iter().any(|&i| i >= b1);
        assert!(!(before && after), "sub-model {name} spans the break {b0}..{b1}");
        assert_eq!(keypoints_in_two_tracks(&sub), 0);
    }

    // Interrupted during the second window (SIGINT), then run again.
    let ws2 = tmp.path().join("interrupted");
    common::copy_dir(&prep, &ws2);
    let args = |ws: &Path| -> Vec<String> {
        let mut a: Vec<String> = vec![
            "reconstruct".into(),
            "--engine".into(),
            "colmap".into(),
            "--images".into(),
            images.display().to_string(),
        ];
        a.extend(["--workspace".into(), ws.display().to_string(), "--profile".into(), "fast".into()]);
        a.extend(["--no-progress".into(), "--ground-truth".into(), gt.display().to_string()]);
        a.extend(common::CUT_BREAK.iter().map(|s| s.to_string()));
        a
    };
    let mut child =
        Command::new(common::bin()).args(args(&ws2)).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while !ws2.join("chunks/001/mapper.log").exists() {
        assert!(t0.elapsed() < Duration::from_secs(900), "window 1 never started");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before window 1");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(500));
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130));
    assert!(ws2.join("chunks/000/done.json").is_file());
    assert!(!ws2.join("chunks/001/done.json").exists());
    assert!(!ws2.join("sparse").exists(), "an interrupted chunked run committed a model");
    common::run_ok(args(&ws2));
    let again = ReconstructReport::read(&ws2.join("report.json")).unwrap();
    let c = again.chunked.as_ref().unwrap();
    assert!(c.windows[0].reused && c.windows[1..].iter().all(|w| !w.reused), "{c:#?}");
    assert_eq!(again.model.as_ref().unwrap().registered_total, m.registered_total);

    // The cluster steps: windows mapped by separate processes at the same time, then the merge.
    let ws3 = tmp.path().join("steps");
    common::copy_dir(&prep, &ws3);
    let n = full.chunked.as_ref().unwrap().windows.len();
    let mut tasks: Vec<_> = (0..n)
        .map(|i| {
            let mut a = args(&ws3);
            a.extend(["--only-chunk".into(), i.to_string()]);
            Command::new(common::bin()).args(a).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
        })
        .collect();
    for (i, t) in tasks.iter_mut().enumerate() {
        let st = t.wait().unwrap();
        assert!(st.success(), "--only-chunk {i} failed");
    }
    let mut merge = args(&ws3);
    merge.push("--chunk-merge".into());
    // Before every window is mapped, --chunk-merge refuses, naming the missing ones.
    let ws4 = tmp.path().join("unmapped");
    common::copy_dir(&prep, &ws4);
    let mut early = args(&ws4);
    early.push("--chunk-merge".into());
    let out = common::run_bin(&early);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("windows are not mapped yet"), "{err}");
    common::run_ok(merge);
    let steps = ReconstructReport::read(&ws3.join("report.json")).unwrap();
    let sm = steps.model.as_ref().unwrap();
    assert_eq!(sm.registered_total, m.registered_total);
    assert_eq!(sm.sub_models.len(), m.sub_models.len());
    let d = common::centre_rmse_between(&ws3, &ws, &gt);
    eprintln!("cluster steps vs one process: centres {:.3} mm apart (RMS)", 1000.0 * d);
    assert!(d < 1e-3, "cluster steps vs one process: centres {d} m apart after a similarity");
}
