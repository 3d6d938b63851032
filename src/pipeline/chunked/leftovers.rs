//! Registering the frames no window placed into the merged models, before their final
//! adjustment. A window that starts inside a head turn in place has no image pair with the
//! parallax to start a model from (COLMAP 3.8 prints `No good initial image pair found`), so
//! its frames end up in no model, although the merged model next to them has already
//! triangulated much of what they see: on the 1,920-frame bench clip 119 frames were left so,
//! in three stretches of 26–65 frames.
//!
//! Each leftover frame goes to the merged model with the nearest frame in clip order (at most a
//! window's length away); a frame that model cannot take is offered, in a second pass, to the
//! nearest other model within the same distance (the model on the other side of a gap between
//! two models: on the 960-frame bench database 14 frames were left in no model after the first
//! pass, each next to a model it had failed in). For each model with candidates, rounds of
//! `colmap image_registrator`
//! (PnP against the model's points, no triangulation) and `colmap point_triangulator` (new
//! points from the poses now known, a points-only adjustment) run over a database of the
//! model's frames and its candidates ([`crate::colmap::database::write_subset`]), until a round
//! registers nothing. Nothing here moves a pose the windows found; the final `bundle_adjuster`
//! refines old and new together. Models are independent, so `--parallel-chunks` of them
//! register at a time, the threads split between them. A newly registered frame that the continuity check
//! ([`super::continuity`]) finds far off its neighbours is removed again; one that fits the
//! model's points much worse than the model's own frames nearest it do is removed after the
//! final adjustment ([`MAX_ERROR_RATIO`], [`LOCAL_REFERENCE_FRAMES`]), unless the clip's frames
//! on both sides of it are in the model and fit ([`poorly_fitting`]).

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use super::heuristics::{LOCAL_REFERENCE_FRAMES, MAX_ERROR_RATIO, MAX_ROUNDS, TRIANGULATOR_BA_ITERATIONS};
use super::stage::ChunkedStage;
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::{get_option, set_option};
use crate::colmap::runner::RunnerError;
use crate::engine::Op;
use crate::pipeline::error::ReconstructError;
use crate::process::Cancel;

/// What registering leftover frames did for one merged model (`report.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LeftoverReport {
    pub model: usize,
    /// 1: the frames' nearest model; 2: the nearest other model, for frames the first pass left.
    #[serde(default = "first_pass")]
    pub pass: usize,
    /// Frames in no model offered to this one (the nearest in clip order, or in the second pass
    /// the nearest other).
    pub candidates: usize,
    /// Of those, registered and kept.
    pub registered: usize,
    /// Registered, then removed again by the continuity check (frame names).
    pub dropped: Vec<String>,
    /// Registered, then removed again for a mean reprojection error above [`MAX_ERROR_RATIO`]
    /// times that of the model's frames nearest it (frame names; with `--no-final-ba` only: with
    /// a final adjustment, that adjustment's report holds them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dropped_for_error: Vec<String>,
    pub rounds: usize,
    pub wall_s: f64,
    /// Why the rounds stopped early, when a COLMAP command failed (the model stays as the
    /// merge left it, with the rounds that succeeded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

fn first_pass() -> usize {
    1
}

/// For each model, the clip frames (indices into `names`) in no model whose nearest registered
/// frame in clip order belongs to it, at most `max_gap` frames away; a tie goes to the model with
/// more frames.
pub fn candidates(models: &[Reconstruction], names: &[String], max_gap: usize) -> Vec<Vec<usize>> {
    nearest_models(models, names, max_gap, &vec![None; names.len()], |_| true)
}

/// The second pass: of `offered` (frame, model it was offered to in the first pass), the frames
/// still in no model, each for the nearest model other than that one, within `max_gap` frames.
pub fn second_candidates(
    models: &[Reconstruction],
    names: &[String],
    max_gap: usize,
    offered: &[(usize, usize)],
) -> Vec<Vec<usize>> {
    let mut tried = vec![None; names.len()];
    for &(f, k) in offered {
        if f < names.len() {
            tried[f] = Some(k);
        }
    }
    nearest_models(models, names, max_gap, &tried, |f| tried[f].is_some())
}

/// For each model, the frames `f` in no model (with `wanted(f)`) whose nearest registered frame
/// in clip order, among the models other than `skip[f]`, belongs to it, at most `max_gap`
/// away; a tie goes to the model with more frames.
fn nearest_models(
    models: &[Reconstruction],
    names: &[String],
    max_gap: usize,
    skip: &[Option<usize>],
    wanted: impl Fn(usize) -> bool,
) -> Vec<Vec<usize>> {
    let frame_of: HashMap<&str, usize> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    // owner[f]: the model holding frame f (the merge gives a frame one model at most).
    let mut owner: Vec<Option<usize>> = vec![None; names.len()];
    for (k, m) in models.iter().enumerate() {
        for im in m.images.values() {
            if let Some(&f) = frame_of.get(im.name.as_str()) {
                owner[f].get_or_insert(k);
            }
        }
    }
    let mut out = vec![Vec::new(); models.len()];
    for f in (0..names.len()).filter(|&f| owner[f].is_none() && wanted(f)) {
        let other = |g: usize| owner[g].filter(|&k| Some(k) != skip[f]);
        let before = (0..f).rev().find_map(|g| other(g).map(|k| (f - g, k)));
        let after = (f + 1..names.len()).find_map(|g| other(g).map(|k| (g - f, k)));
        let best = match (before, after) {
            (Some(b), Some(a)) if a.0 < b.0 || (a.0 == b.0 && models[a.1].images.len() > models[b.1].images.len()) => {
                Some(a)
            }
            (Some(b), _) => Some(b),
            (None, a) => a,
        };
        if let Some((_, k)) = best.filter(|(gap, _)| *gap <= max_gap) {
            out[k].push(f);
        }
    }
    out
}

/// One merged model's leftover frames: `candidates` (indices into the stage's frame names)
/// into merged model `model_index` (`model`, whose files the caller wrote to `src`), in pass
/// `pass`, working in `dir`.
pub struct LeftoverJob {
    pub model_index: usize,
    pub pass: usize,
    pub model: Reconstruction,
    pub src: PathBuf,
    pub candidates: Vec<usize>,
    pub dir: PathBuf,
    /// Remove the new frames that fit the model's points poorly ([`poorly_fitting`]) here; with
    /// a final adjustment to come, that adjustment's stage judges them instead
    /// ([`super::adjust`]).
    pub judge_error: bool,
}

/// Registers a job's frames into its model with `threads` threads and returns the extended
/// model. A failed COLMAP command ends the rounds with the model as the last good round left
/// it (the error in the report); cancelling stops the run.
pub async fn register(
    stage: &ChunkedStage,
    job: LeftoverJob,
    threads: usize,
    mut cancel: Cancel,
) -> Result<(Reconstruction, LeftoverReport), ReconstructError> {
    let LeftoverJob { model_index: k, pass, model: merged, src, candidates, dir, judge_error } = job;
    let (src, dir, candidates, cancel) = (src.as_path(), dir.as_path(), candidates.as_slice(), &mut cancel);
    let t0 = Instant::now();
    let err = |m: String| ReconstructError::Stage { stage: "mapper".into(), message: m };
    let mut model = merged;
    let mut report = LeftoverReport { model: k, pass, candidates: candidates.len(), ..Default::default() };
    // Log names: the first pass as before, the second with its number.
    let tag = if pass == 1 { format!("leftovers_{k}") } else { format!("leftovers_{k}_pass{pass}") };
    if candidates.is_empty() {
        return Ok((model, report));
    }
    std::fs::create_dir_all(dir).map_err(|e| err(format!("{}: {e}", dir.display())))?;
    let before: HashSet<String> = model.images.values().map(|im| im.name.clone()).collect();
    let mut names: Vec<String> = before.iter().cloned().collect();
    names.extend(candidates.iter().map(|&f| stage.names[f].clone()));
    names.sort();
    let db = dir.join("leftovers.db");
    crate::colmap::database::write_subset(&stage.db(), &db, &names)
        .map_err(|e| err(format!("leftover frames of model {k}: {e}")))?;
    // The mapper's own thresholds (abs_pose_*, filter_*, tri_*) apply; paths are this step's.
    let mut options: Vec<(String, String)> =
        stage.mapper_options.iter().filter(|(k, _)| k.starts_with("Mapper.")).cloned().collect();
    set_option(&mut options, "Mapper.num_threads", threads.to_string());
    set_option(&mut options, "Mapper.ba_global_max_num_iterations", TRIANGULATOR_BA_ITERATIONS.to_string());
    set_option(&mut options, "database_path", db.display().to_string());
    let image_path = get_option(&stage.mapper_options, "image_path").map(str::to_string);
    let logs = stage.ws.join("logs");
    let mut current = src.to_path_buf();
    let mut registered = model.images.len();
    for round in 1..=MAX_ROUNDS {
        let reg = dir.join(format!("round{round}_registered"));
        let tri = dir.join(format!("round{round}_triangulated"));
        for d in [&reg, &tri] {
            let _ = std::fs::remove_dir_all(d);
            std::fs::create_dir_all(d).map_err(|e| err(format!("{}: {e}", d.display())))?;
        }
        let mut o = options.clone();
        set_option(&mut o, "input_path", current.display().to_string());
        set_option(&mut o, "output_path", reg.display().to_string());
        let name = format!("{tag}_round{round}_register");
        if let Err(e) = run(stage, &name, Op::RegisterImages, o, &logs, cancel).await? {
            report.error = Some(e);
            break;
        }
        let m = model::read_model(&reg).map_err(|e| err(format!("image_registrator output: {e}")))?;
        report.rounds = round;
        if m.images.len() <= registered {
            break;
        }
        registered = m.images.len();
        let mut o = options.clone();
        if let Some(p) = &image_path {
            set_option(&mut o, "image_path", p.clone());
        }
        set_option(&mut o, "input_path", reg.display().to_string());
        set_option(&mut o, "output_path", tri.display().to_string());
        let name = format!("{tag}_round{round}_triangulate");
        match run(stage, &name, Op::Triangulate, o, &logs, cancel).await? {
            Ok(()) => {
                current = tri;
                model = model::read_model(&current).map_err(|e| err(format!("point_triangulator output: {e}")))?;
            }
            Err(e) => {
                // The registered frames stand without new points; the next round would find
                // nothing new to see.
                model = m;
                report.error = Some(e);
                break;
            }
        }
        if registered == names.len() {
            break;
        }
    }
    // Only frames this step added are judged: the windows' frames passed the check already.
    let jumps: Vec<u32> = super::continuity::jumping_frames(&model, &stage.frame_of(), 1)
        .into_iter()
        .filter(|id| !before.contains(&model.images[id].name))
        .collect();
    report.dropped = jumps.iter().map(|id| model.images[id].name.clone()).collect();
    super::continuity::remove_images(&mut model, &jumps);
    let poor = if judge_error { poorly_fitting(&model, &before, &stage.frame_of()) } else { Vec::new() };
    report.dropped_for_error = poor.iter().map(|id| model.images[id].name.clone()).collect();
    super::continuity::remove_images(&mut model, &poor);
    report.registered = model.images.len() - before.len();
    report.wall_s = t0.elapsed().as_secs_f64();
    if let Err((p, e)) = crate::colmap::database::remove_database_files(&db) {
        tracing::warn!("chunks: could not remove {}: {e}", p.display());
    }
    tracing::info!(
        "chunks: model {k}, pass {pass}: registered {} of {} leftover frame(s) in {} round(s), {:.1} s{}{}",
        report.registered,
        report.candidates,
        report.rounds,
        report.wall_s,
        if report.dropped.is_empty() { String::new() } else { format!(" ({} dropped as jumps)", report.dropped.len()) },
        if report.dropped_for_error.is_empty() {
            String::new()
        } else {
            format!(" ({} dropped for their reprojection error)", report.dropped_for_error.len())
        }
    );
    Ok((model, report))
}

/// Mean reprojection error (pixels) of each image over its observations that project; images
/// without one are left out.
pub fn image_errors(model: &Reconstruction) -> HashMap<u32, f64> {
    let mut sums: HashMap<u32, (f64, usize)> = HashMap::new();
    for p in model.points3d.values() {
        for t in &p.track {
            if let Some(e) = super::merge::observation_error(model, &p.xyz, t) {
                let s = sums.entry(t.image_id).or_default();
                s.0 += e;
                s.1 += 1;
            }
        }
    }
    sums.into_iter().map(|(id, (sum, n))| (id, sum / n as f64)).collect()
}

/// Image ids of `model`'s frames not in `before` whose mean reprojection error is above
/// [`MAX_ERROR_RATIO`] times the median of the [`LOCAL_REFERENCE_FRAMES`] `before` frames
/// nearest it in clip order (`frame_of`: a name's position in the clip; a frame not in it is
/// compared with every `before` frame). None when no `before` frame has an error to compare with.
pub fn poorly_fitting(model: &Reconstruction, before: &HashSet<String>, frame_of: &HashMap<&str, usize>) -> Vec<u32> {
    let errors = image_errors(model);
    // The `before` frames' errors, and those with a clip position in clip order.
    let old: Vec<(Option<usize>, f64)> = model
        .images
        .values()
        .filter(|im| before.contains(&im.name))
        .filter_map(|im| Some((frame_of.get(im.name.as_str()).copied(), *errors.get(&im.id)?)))
        .collect();
    if old.is_empty() {
        return Vec::new();
    }
    let mut placed: Vec<(usize, f64)> = old.iter().filter_map(|&(f, e)| Some((f?, e))).collect();
    placed.sort_by_key(|&(f, _)| f);
    // (id, its error, its neighbours' median) of each new frame above the ratio.
    let mut poor: Vec<(u32, f64, f64)> = model
        .images
        .values()
        .filter(|im| !before.contains(&im.name))
        .filter_map(|im| {
            let e = *errors.get(&im.id)?;
            let mut near = match frame_of.get(im.name.as_str()) {
                Some(&f) if !placed.is_empty() => nearest_errors(&placed, f, LOCAL_REFERENCE_FRAMES),
                _ => old.iter().map(|&(_, e)| e).collect(),
            };
            let m = crate::geometry::robust::median_in_place(&mut near)?;
            (e > MAX_ERROR_RATIO * m).then_some((im.id, e, m))
        })
        .collect();
    // A poor frame between two that fit (the clip's frames just before and after it, both in
    // the model, old or new) stays: the ratio is for a stretch placed wrong at a model's end,
    // with nothing beyond it to hold it; removing one frame from the middle of a stretch would
    // not remove the stretch, and a frame off its two neighbours is the continuity check's.
    let fitting: HashSet<usize> = model
        .images
        .values()
        .filter(|im| !poor.iter().any(|&(id, _, _)| id == im.id))
        .filter_map(|im| frame_of.get(im.name.as_str()).copied())
        .collect();
    poor.retain(|&(id, _, _)| {
        let held = frame_of
            .get(model.images[&id].name.as_str())
            .is_some_and(|&f| f > 0 && fitting.contains(&(f - 1)) && fitting.contains(&(f + 1)));
        !held
    });
    let mut out: Vec<u32> = poor
        .iter()
        .map(|&(id, e, m)| {
            tracing::info!(
                "chunks: {} fits the model's points at {e:.2} px, its neighbours at {m:.2} px",
                model.images[&id].name
            );
            id
        })
        .collect();
    out.sort_unstable();
    out
}

/// The errors of the `k` entries of `old` (sorted by frame) nearest frame `f`, the earlier on a
/// tie.
fn nearest_errors(old: &[(usize, f64)], f: usize, k: usize) -> Vec<f64> {
    // old[..hi] are at or before f, old[hi..] after; walk outwards from there.
    let mut hi = old.partition_point(|&(g, _)| g <= f);
    let mut lo = hi;
    let mut out = Vec::with_capacity(k);
    while out.len() < k && (lo > 0 || hi < old.len()) {
        let take_before = match (lo.checked_sub(1).map(|i| old[i].0), old.get(hi).map(|o| o.0)) {
            (Some(b), Some(a)) => f - b <= a - f,
            (Some(_), None) => true,
            _ => false,
        };
        if take_before {
            lo -= 1;
            out.push(old[lo].1);
        } else {
            out.push(old[hi].1);
            hi += 1;
        }
    }
    out
}

/// Runs one operation of this step: `Ok(Err(message))` when it failed (the caller keeps
/// what it has), `Err` when cancelled.
pub(crate) async fn run(
    stage: &ChunkedStage,
    name: &str,
    op: Op,
    options: Vec<(String, String)>,
    logs: &Path,
    cancel: &mut Cancel,
) -> Result<Result<(), String>, ReconstructError> {
    let log = logs.join(format!("{name}.log"));
    match stage.run_child(name.to_string(), "", op, options, 0, &log, cancel).await? {
        Ok(_) => Ok(Ok(())),
        Err(e @ RunnerError::Cancelled { .. }) => Err(ReconstructError::Runner(e)),
        Err(e) => {
            tracing::warn!("chunks: {name} failed, keeping the model without it: {e}");
            Ok(Err(format!("{}: {e} (log {})", op.colmap_command(), log.display())))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::model::Image;
    use crate::geometry::Rigid3;

    fn model_of(frames: &[usize]) -> Reconstruction {
        let mut m = Reconstruction::default();
        for &f in frames {
            let id = f as u32 + 1;
            m.images.insert(
                id,
                Image {
                    id,
                    cam_from_world: Rigid3::identity(),
                    camera_id: 1,
                    name: format!("f{f:03}.jpg"),
                    points2d: Vec::new(),
                },
            );
        }
        m
    }

    #[test]
    fn a_leftover_frame_goes_to_the_nearest_model_within_the_gap() {
        let names: Vec<String> = (0..30).map(|f| format!("f{f:03}.jpg")).collect();
        // Model 0: frames 0..10; model 1: 14..20 and 25; frames 10..14, 20..25, 26..30 left.
        let a = model_of(&(0..10).collect::<Vec<_>>());
        let mut frames_b: Vec<usize> = (14..20).collect();
        frames_b.push(25);
        let b = model_of(&frames_b);
        let c = candidates(&[a.clone(), b.clone()], &names, 3);
        // 10, 11 nearer model 0; 12 is 3 from model 0 and 2 from model 1; 13 nearer 1; 20..25
        // and 26..29 within 3 of model 1's frames; 29 is 4 away and stays out.
        assert_eq!(c[0], vec![10, 11]);
        assert_eq!(c[1], vec![12, 13, 20, 21, 22, 23, 24, 26, 27, 28]);
        // A tie goes to the larger model: frame 12 between frames 9 (model 0, 10 frames) and
        // 15 (model 1 from 15, 5 frames) when both are 3 away.
        let b2 = model_of(&(15..20).collect::<Vec<_>>());
        let c = candidates(&[a, b2], &names, 3);
        assert!(c[0].contains(&12) && !c[1].contains(&12));
    }

    /// Clip positions of [`crate::pipeline::chunked::merge::tests::scene`]'s frame names.
    fn positions(m: &Reconstruction) -> HashMap<&str, usize> {
        m.images.values().map(|im| (im.name.as_str(), im.id as usize - 1)).collect()
    }

    /// Moves every observation of image `id` with a point by `d` pixels along (1, -1).
    fn shift_observations(m: &mut Reconstruction, id: u32, d: f64) {
        for p in m.images.get_mut(&id).unwrap().points2d.iter_mut().filter(|p| p.point3d_id != u64::MAX) {
            p.xy += nalgebra::Vector2::new(d, -d);
        }
    }

    #[test]
    fn a_new_frame_that_fits_the_points_much_worse_than_the_models_own_is_dropped() {
        // Eight frames seeing one wall, every observation 0.14 px off its point; 7 and 8 new.
        let mut m = crate::pipeline::chunked::merge::tests::scene(8);
        let before: HashSet<String> = m.images.values().filter(|im| im.id <= 6).map(|im| im.name.clone()).collect();
        let m0 = m.clone();
        let at = positions(&m0);
        assert!(poorly_fitting(&m, &before, &at).is_empty());
        // Frame 8 placed 5 cm sideways: about 2.5 px off at the wall's 6 m.
        m.images.get_mut(&8).unwrap().cam_from_world.translation.x += 0.05;
        assert!(image_errors(&m)[&8] > 10.0 * image_errors(&m)[&7]);
        assert_eq!(poorly_fitting(&m, &before, &at), vec![8]);
        // Without clip positions it is compared with every old frame, with the same result.
        assert_eq!(poorly_fitting(&m, &before, &HashMap::new()), vec![8]);
        // An old frame as bad is the model's business, not this check's; and with no old frame
        // there is nothing to compare with.
        m.images.get_mut(&8).unwrap().cam_from_world.translation.x -= 0.05;
        m.images.get_mut(&2).unwrap().cam_from_world.translation.x += 0.05;
        assert!(poorly_fitting(&m, &before, &at).is_empty());
        assert!(poorly_fitting(&m, &HashSet::new(), &at).is_empty());
    }

    #[test]
    fn a_new_frame_is_compared_with_the_model_frames_nearest_it_in_the_clip() {
        // Thirty frames; the first fifteen fit their points worse (0.57 px, the rest 0.14 px),
        // as a stretch with fewer or farther points does. The two ends, frames 0 and 29, are
        // new, both 0.85 px (0.6 px along (1, -1) in all from the scene's 0.1).
        let mut m = crate::pipeline::chunked::merge::tests::scene(30);
        for id in 1..=15 {
            shift_observations(&mut m, id, 0.3);
        }
        shift_observations(&mut m, 1, 0.2);
        shift_observations(&mut m, 30, 0.5);
        let new = |ids: &[u32]| -> HashSet<String> {
            m.images.values().filter(|im| !ids.contains(&im.id)).map(|im| im.name.clone()).collect()
        };
        let before = new(&[1, 30]);
        let e = image_errors(&m);
        assert!((e[&2] - 0.566).abs() < 0.01 && (e[&20] - 0.141).abs() < 0.01 && (e[&1] - 0.849).abs() < 0.01);
        let at = positions(&m);
        // Against its neighbours (0.57 px) frame 0 is 1.5x and stays; frame 29, 6x, goes.
        assert_eq!(poorly_fitting(&m, &before, &at), vec![30]);
        // Against every old frame (median 0.35 px) frame 0 would be 2.4x and go as well.
        assert_eq!(poorly_fitting(&m, &before, &HashMap::new()), vec![1, 30]);
    }

    #[test]
    fn a_poor_new_frame_between_two_that_fit_stays() {
        // Frame 20 new and 6x its neighbours' error, with frames 19 and 21 in the model.
        let mut m = crate::pipeline::chunked::merge::tests::scene(30);
        shift_observations(&mut m, 21, 0.5);
        let before: HashSet<String> = m.images.values().filter(|im| im.id != 21).map(|im| im.name.clone()).collect();
        let m0 = m.clone();
        let at = positions(&m0);
        assert!(poorly_fitting(&m, &before, &at).is_empty());
        // With frame 21 new and as poor, neither of the two is held by two that fit.
        shift_observations(&mut m, 22, 0.5);
        let before: HashSet<String> =
            m.images.values().filter(|im| ![21, 22].contains(&im.id)).map(|im| im.name.clone()).collect();
        assert_eq!(poorly_fitting(&m, &before, &at), vec![21, 22]);
        // A gap beside it (frame 21 in no model) leaves it unheld too.
        let mut m2 = m.clone();
        shift_observations(&mut m2, 22, -0.5);
        m2.images.remove(&22);
        let before: HashSet<String> = m2.images.values().filter(|im| im.id != 21).map(|im| im.name.clone()).collect();
        assert_eq!(poorly_fitting(&m2, &before, &at), vec![21]);
    }

    #[test]
    fn the_second_pass_offers_what_the_first_left_to_the_nearest_other_model() {
        let names: Vec<String> = (0..30).map(|f| format!("f{f:03}.jpg")).collect();
        // Model 0: frames 0..10, and 11, which the first pass took; model 1: 14..20.
        let mut frames_a: Vec<usize> = (0..10).collect();
        frames_a.push(11);
        let a = model_of(&frames_a);
        let b = model_of(&(14..20).collect::<Vec<_>>());
        // First pass offered 10 and 11 to model 0, 12 and 13 to model 1; 29 was never offered.
        let offered = [(10, 0), (11, 0), (12, 1), (13, 1)];
        let c = second_candidates(&[a.clone(), b.clone()], &names, 4, &offered);
        // 11 is registered; 10 goes to model 1 (4 frames from 14), 12 and 13 to model 0.
        assert_eq!(c[0], vec![12, 13]);
        assert_eq!(c[1], vec![10]);
        // Beyond the gap a frame is not offered again.
        let c = second_candidates(&[a, b], &names, 3, &offered);
        assert_eq!(c[0], vec![12, 13]);
        assert!(c[1].is_empty());
    }
}
