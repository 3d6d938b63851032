//! Mapping one window of a chunked run into `WS/chunks/NNN/`: its own database copy, the
//! mapper over its frames, the runs again that a window may need (its own camera when window
//! 0's did not fit, without frames it placed far off their neighbours, its keyframes registered
//! by PnP after a run over the other keyframes), and `done.json` written last. Every command
//! goes through the run's [`crate::engine::Backend`], so both engines map a window alike.

use std::path::{Path, PathBuf};

use super::camera::{self, SharedCamera};
pub use super::heuristics::MIN_TWICE_REGISTERED_SHARE;
use super::stage::{ChunkedStage, DONE, JumpRemap, WINDOW_DB, WindowReport, stage_err};
use super::windows::Window;
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::{get_option, set_option};
use crate::engine::Op;
use crate::pipeline::error::{ReconstructError, ws_err};
use crate::process::Cancel;

/// Maps one window into `WS/chunks/NNN/` (reused when done). The database is only read.
pub async fn map_window(
    stage: &ChunkedStage,
    w: Window,
    threads: usize,
    mut cancel: Cancel,
) -> Result<WindowReport, ReconstructError> {
    if let Some(r) = stage.done(&w) {
        tracing::info!("chunks: window {} reused", w.index);
        return Ok(r);
    }
    let fingerprint = match (stage.window_fingerprint(&w), &stage.camera) {
        (Some(f), Some(c)) if stage.keeps_camera(&w) => {
            if c.db_state(&stage.db()).map_err(stage_err)? != camera::DbState::Shared {
                return Err(stage_err(format!(
                    "window {}: the database does not hold window 0's camera yet (`--chunk-prepare` or `--only-chunk 0` writes it)",
                    w.index
                )));
            }
            f
        }
        (Some(f), _) => f,
        (None, _) => {
            return Err(stage_err(format!(
                "window {} keeps window 0's camera, and window 0 is not mapped yet: map it first (`--chunk-prepare` maps it, or `--only-chunk 0`)",
                w.index
            )));
        }
    };
    let dir = stage.window_dir(&w);
    let staging = dir.join(".staging");
    let sparse = dir.join("sparse");
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(ws_err(&staging))?;
    }
    std::fs::create_dir_all(&staging).map_err(ws_err(&staging))?;
    let _ = std::fs::remove_file(dir.join(DONE));
    let list = dir.join("image_list.txt");
    let names = stage.window_names(&w);
    let text: String = names.iter().map(|n| format!("{n}\n")).collect();
    crate::io_util::write_bytes_atomic(&list, text.as_bytes()).map_err(ws_err(&list))?;

    // The window maps over its own copy of the database (see `WINDOW_DB`). A run over the
    // other keyframes holds the window's keyframes too, for the PnP step below (the mapper
    // maps only the listed frames).
    let window_db = dir.join(WINDOW_DB);
    let keyframes = if w.other_keyframes {
        stage.windows().get(w.index).map(|k| stage.window_names(k)).unwrap_or_default()
    } else {
        Vec::new()
    };
    let mut db_names = names.clone();
    db_names.extend(keyframes.iter().filter(|n| !names.contains(n)).cloned());
    db_names.sort();
    crate::colmap::database::write_subset(&stage.db(), &window_db, &db_names)
        .map_err(|e| stage_err(format!("window {}: its database: {e}", w.index)))?;
    let db = window_db.as_path();
    let keeps = stage.keeps_camera(&w);
    let log = dir.join("mapper.log");
    let (mut wall_s, mut subs) = run_window(stage, &w, db, &list, &staging, &log, threads, keeps, &mut cancel).await?;
    // A window that registers under half its frames, or splits into sub-models holding many
    // frames twice, with window 0's camera is mapped again refining its own, and the run whose
    // largest sub-model is larger is kept (see `retries_own_camera`).
    let mut retried_own_camera = false;
    let registered = registered_frames(&subs);
    // Registrations beyond a frame's first: COLMAP may register a frame in two sub-models.
    let twice = subs.iter().map(|(_, m)| m.images.len()).sum::<usize>() - registered;
    if keeps && retries_own_camera(w.len(), registered, twice) {
        tracing::warn!(
            "chunks: window {} registered {registered} of {} frames in {} sub-model(s) ({twice} in two) with window 0's camera; mapping it again with its own",
            w.index,
            w.len(),
            subs.len()
        );
        let retry = dir.join(".staging-own-camera");
        empty_dir(&retry)?;
        let log2 = dir.join("mapper-own-camera.log");
        let (wall2, subs2) = run_window(stage, &w, db, &list, &retry, &log2, threads, false, &mut cancel).await?;
        wall_s += wall2;
        retried_own_camera = largest(&subs2) > largest(&subs);
        keep_one(&staging, &retry, retried_own_camera)?;
        if retried_own_camera {
            subs = subs2;
        }
    }
    // A frame far off its neighbours in clip order (see `continuity`) is dropped before the
    // merge anyway, but when it is one of the mapper's initial pair the whole window grew from a
    // wrong relative pose. Seen on the 240-frame test clip: window 1 started from frames 100 and
    // 108, put 108 0.85 m (40°) off, and the rest bent by 2° (105 mm from the truth); mapped
    // again without frame 108 it started from 99 and 107 and came out at 11 mm. Mapping again
    // costs one window's time and only happens for a window with such a frame.
    let (wall_again, remapped_without_jumps) =
        remap_without_jumps(stage, &w, db, &names, &mut subs, keeps && !retried_own_camera, threads, &mut cancel)
            .await?;
    wall_s += wall_again;
    let registered = registered_frames(&subs);
    let mut keyframes_registered_by_pnp = 0;
    if w.other_keyframes && !keyframes.is_empty() {
        keyframes_registered_by_pnp = register_keyframes(stage, &w, db, &staging, &dir, threads, &mut cancel).await?;
    }
    // The window's model is safe in staging; a copy left behind only costs disk, so it is
    // reported and the window still counts as done.
    if let Err((p, e)) = crate::colmap::database::remove_database_files(&window_db) {
        tracing::warn!("window {}: cannot remove {}: {e}", w.index, p.display());
    }
    if sparse.exists() {
        std::fs::remove_dir_all(&sparse).map_err(ws_err(&sparse))?;
    }
    std::fs::rename(&staging, &sparse).map_err(ws_err(&sparse))?;
    let r = WindowReport {
        index: w.index,
        start: w.start,
        end: w.end,
        frames: w.len(),
        registered,
        submodels: subs.len(),
        wall_s,
        reused: false,
        retried_own_camera,
        remapped_without_jumps,
        every_frame: w.every_frame,
        other_keyframes: w.other_keyframes,
        keyframes_registered_by_pnp,
        fingerprint,
        log,
    };
    let done = dir.join(DONE);
    crate::io_util::write_json_atomic(&done, &r).map_err(ws_err(&done))?;
    tracing::info!(
        "chunks: window {} mapped in {:.1} s: {}/{} frames in {} sub-model(s)",
        w.index,
        r.wall_s,
        r.registered,
        r.frames,
        r.submodels
    );
    Ok(r)
}

/// A window that placed frames far off their neighbours (see `continuity`) mapped again
/// without them, into `dir/.staging-without-jumps`; the second run replaces `subs` (and the
/// staging folder) when [`keep_second_run`] says so. Returns the second run's seconds and what
/// was done, `None` when no frame jumped.
#[allow(clippy::too_many_arguments)]
async fn remap_without_jumps(
    stage: &ChunkedStage,
    w: &Window,
    db: &Path,
    names: &[String],
    subs: &mut Vec<(String, Reconstruction)>,
    keeps_camera: bool,
    threads: usize,
    cancel: &mut Cancel,
) -> Result<(f64, Option<JumpRemap>), ReconstructError> {
    let jumps = jumping_names(stage, subs);
    if jumps.is_empty() {
        return Ok((0.0, None));
    }
    let dir = stage.window_dir(w);
    let staging = dir.join(".staging");
    tracing::warn!(
        "chunks: window {} placed {} frame(s) far off their neighbours ({}); mapping it again without them",
        w.index,
        jumps.len(),
        jumps.join(", ")
    );
    let retry = dir.join(".staging-without-jumps");
    empty_dir(&retry)?;
    let list_again = dir.join("image_list_without_jumps.txt");
    let text: String = names.iter().filter(|n| !jumps.contains(n)).map(|n| format!("{n}\n")).collect();
    crate::io_util::write_bytes_atomic(&list_again, text.as_bytes()).map_err(ws_err(&list_again))?;
    let log_again = dir.join("mapper-without-jumps.log");
    let (wall_again, subs_again) =
        run_window(stage, w, db, &list_again, &retry, &log_again, threads, keeps_camera, cancel).await?;
    let (first, second) = (registered_frames(subs), registered_frames(&subs_again));
    let kept = keep_second_run(first, jumps.len(), second, jumping_names(stage, &subs_again).len());
    tracing::info!(
        "chunks: window {} without those frames: {second} registered (first run {first}); {}",
        w.index,
        if kept { "kept" } else { "first run kept" }
    );
    keep_one(&staging, &retry, kept)?;
    if kept {
        *subs = subs_again;
    }
    Ok((wall_again, Some(JumpRemap { frames: jumps, registered_first: first, registered_second: second, kept })))
}

/// After a run over the other keyframes: the window's own keyframes registered into each of its
/// sub-models in `staging` by PnP against the sub-model's points (`colmap image_registrator`
/// over the window's database, which holds them; no triangulation, and no pose the mapper found
/// moves), each sub-model replaced by its extended copy. Why: the other keyframes are frames
/// the neighbouring windows did not map, so without this the run would share no frame with
/// them and join nothing in the merge (seen on the 960-frame database of `cargo bench --bench chunked`, seed 12: one
/// model more). Returns the keyframes registered (a frame in two sub-models counted once); a
/// failed command leaves that sub-model as the mapper left it.
async fn register_keyframes(
    stage: &ChunkedStage,
    w: &Window,
    db: &Path,
    staging: &Path,
    dir: &Path,
    threads: usize,
    cancel: &mut Cancel,
) -> Result<usize, ReconstructError> {
    let mut options: Vec<(String, String)> =
        window_options(stage, w, threads, false).into_iter().filter(|(k, _)| k.starts_with("Mapper.")).collect();
    set_option(&mut options, "database_path", db.display().to_string());
    let mut subs: Vec<PathBuf> = std::fs::read_dir(staging)
        .map_err(ws_err(staging))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("images.bin").is_file())
        .collect();
    subs.sort();
    let mut added = std::collections::BTreeSet::new();
    for sub in subs {
        let name = sub.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let before = model::read_model(&sub).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?;
        let out = staging.join(format!(".pnp-{name}"));
        empty_dir(&out)?;
        let mut o = options.clone();
        set_option(&mut o, "input_path", sub.display().to_string());
        set_option(&mut o, "output_path", out.display().to_string());
        let tag = format!("image_registrator-{name}");
        match super::leftovers::run(stage, &tag, Op::RegisterImages, o, dir, cancel).await? {
            Ok(()) => {
                let after = model::read_model(&out).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?;
                let old: std::collections::HashSet<&str> = before.images.values().map(|im| im.name.as_str()).collect();
                added.extend(after.images.values().map(|im| im.name.clone()).filter(|n| !old.contains(n.as_str())));
                std::fs::remove_dir_all(&sub).map_err(ws_err(&sub))?;
                std::fs::rename(&out, &sub).map_err(ws_err(&sub))?;
            }
            Err(e) => {
                tracing::warn!("chunks: window {}: keyframes not registered into sub-model {name}: {e}", w.index);
                let _ = std::fs::remove_dir_all(&out);
            }
        }
    }
    tracing::info!("chunks: window {}: {} of its keyframes registered by PnP", w.index, added.len());
    Ok(added.len())
}

/// `dir` created empty (what an interrupted run left there removed).
fn empty_dir(dir: &Path) -> Result<(), ReconstructError> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(ws_err(dir))?;
    }
    std::fs::create_dir_all(dir).map_err(ws_err(dir))
}

/// After a window's second run into `retry`: with `second`, it replaces `staging`; otherwise it
/// is removed.
fn keep_one(staging: &Path, retry: &Path, second: bool) -> Result<(), ReconstructError> {
    if second {
        std::fs::remove_dir_all(staging).map_err(ws_err(staging))?;
        std::fs::rename(retry, staging).map_err(ws_err(staging))
    } else {
        std::fs::remove_dir_all(retry).map_err(ws_err(retry))
    }
}

/// Whether a window's second run, mapped without the `left_out` frames its first run placed far
/// off their neighbours, replaces the first: it must place no frame so, and register at least
/// what the first run keeps after the merge drops those frames.
fn keep_second_run(first: usize, left_out: usize, second: usize, second_jumps: usize) -> bool {
    second_jumps == 0 && second + left_out >= first
}

/// Names of the frames that some sub-model of `subs` places far off their neighbours.
fn jumping_names(stage: &ChunkedStage, subs: &[(String, Reconstruction)]) -> Vec<String> {
    let frame_of = stage.frame_of();
    let mut names = std::collections::BTreeSet::new();
    for (_, m) in subs {
        names.extend(
            super::continuity::jumping_frames(m, &frame_of, stage.chunk.stride)
                .iter()
                .map(|id| m.images[id].name.clone()),
        );
    }
    names.into_iter().collect()
}

/// Frames of the largest of `subs`.
fn largest(subs: &[(String, Reconstruction)]) -> usize {
    subs.iter().map(|(_, m)| m.images.len()).max().unwrap_or(0)
}

/// Frames registered in at least one of `subs` (COLMAP may register a frame in two).
fn registered_frames(subs: &[(String, Reconstruction)]) -> usize {
    subs.iter().flat_map(|(_, m)| m.images.keys()).collect::<std::collections::BTreeSet<_>>().len()
}

/// Whether a window of `frames` frames whose first run (window 0's camera fixed) registered
/// `registered` of them, `twice` of those in a second sub-model, is mapped again refining its
/// own camera: under half registered (at 960 frames a window whose fixed-camera start found a
/// weak initial pair registered 13 of 120, and 88 with its own intrinsics), or a split holding
/// [`MIN_TWICE_REGISTERED_SHARE`] of its frames twice.
fn retries_own_camera(frames: usize, registered: usize, twice: usize) -> bool {
    2 * registered < frames || twice as f64 >= MIN_TWICE_REGISTERED_SHARE * frames as f64
}

/// One mapper over window `w`'s frames in `db` (the window's database) into `out`; with
/// `keep_camera`, the shared camera fixed. Returns (seconds, sub-models).
#[allow(clippy::too_many_arguments)]
async fn run_window(
    stage: &ChunkedStage,
    w: &Window,
    db: &Path,
    list: &Path,
    out: &Path,
    log: &Path,
    threads: usize,
    keep_camera: bool,
    cancel: &mut Cancel,
) -> Result<(f64, Vec<(String, Reconstruction)>), ReconstructError> {
    let mut options = window_options(stage, w, threads, keep_camera);
    set_option(&mut options, "output_path", out.display().to_string());
    set_option(&mut options, "image_list_path", list.display().to_string());
    set_option(&mut options, "database_path", db.display().to_string());
    let what = format!("window {} (frames {}..{}) ", w.index, w.start, w.end);
    let name = format!("chunk_{:03}", w.index);
    let run = stage.run_child(name, &what, Op::Map, options, w.len() as u64, log, cancel).await??;
    let subs = if has_model(out) {
        model::read_sparse(out).map_err(|e| stage_err(format!("window {}: {e}", w.index)))?
    } else {
        Vec::new()
    };
    Ok((run.wall_s, subs))
}

/// The mapper's options for window `w` without its paths: the stage's, `threads` threads, the
/// shared camera fixed with `keep_camera`, and for an every-frame run global adjustments of at
/// most [`super::remap::EVERY_FRAME_BA_ITERATIONS`] iterations (fewer where the profile says so).
fn window_options(stage: &ChunkedStage, w: &Window, threads: usize, keep_camera: bool) -> Vec<(String, String)> {
    let mut options = stage.mapper_options.clone();
    set_option(&mut options, "Mapper.num_threads", threads.to_string());
    if w.every_frame {
        let cap = super::remap::EVERY_FRAME_BA_ITERATIONS;
        let it = get_option(&options, "Mapper.ba_global_max_num_iterations").and_then(|v| v.parse::<usize>().ok());
        set_option(&mut options, "Mapper.ba_global_max_num_iterations", it.unwrap_or(cap).min(cap).to_string());
    }
    if keep_camera {
        for (k, v) in SharedCamera::mapper_options() {
            set_option(&mut options, k, v.to_string());
        }
    }
    options
}

/// Whether a mapper's output folder holds at least one model (`k/images.bin` or `.txt`).
pub fn has_model(sparse: &Path) -> bool {
    std::fs::read_dir(sparse)
        .map(|rd| rd.flatten().any(|e| e.path().join("images.bin").is_file() || e.path().join("images.txt").is_file()))
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::super::stage::tests::stage;
    use super::*;

    #[test]
    fn every_frame_runs_cap_their_global_adjustments_and_keyframe_runs_keep_the_profiles() {
        let tmp = tempfile::tempdir().unwrap();
        let mut s = stage(tmp.path());
        s.mapper_options.push(("Mapper.ba_global_max_num_iterations".into(), "30".into()));
        let w = s.windows().remove(1);
        let it = |o: &[(String, String)]| get_option(o, "Mapper.ba_global_max_num_iterations").map(str::to_string);
        let keyframes = window_options(&s, &w, 1, true);
        assert_eq!(it(&keyframes).as_deref(), Some("30"));
        assert_eq!(get_option(&keyframes, "Mapper.num_threads"), Some("1"));
        assert_eq!(get_option(&keyframes, "Mapper.ba_refine_focal_length"), Some("0"));
        let every = window_options(&s, &w.every_frame(), 2, false);
        assert_eq!(it(&every), Some(super::super::remap::EVERY_FRAME_BA_ITERATIONS.to_string()));
        assert_eq!(get_option(&every, "Mapper.ba_refine_focal_length"), None);
        // A profile asking for fewer keeps them; one saying nothing gets the cap.
        set_option(&mut s.mapper_options, "Mapper.ba_global_max_num_iterations", "4");
        assert_eq!(it(&window_options(&s, &w.every_frame(), 2, false)).as_deref(), Some("4"));
        s.mapper_options.retain(|(k, _)| k != "Mapper.ba_global_max_num_iterations");
        assert_eq!(
            it(&window_options(&s, &w.every_frame(), 2, false)),
            Some(super::super::remap::EVERY_FRAME_BA_ITERATIONS.to_string())
        );
    }

    #[test]
    fn only_a_window_registering_under_half_or_holding_many_frames_twice_retries_its_own_camera() {
        // The cases measured (see `MIN_TWICE_REGISTERED_SHARE`).
        assert!(retries_own_camera(120, 13, 0), "13 of 120 registered");
        assert!(retries_own_camera(80, 80, 20), "24 + 76 of 80 with 20 in both");
        assert!(!retries_own_camera(60, 60, 5), "a keyframe window's clean split");
        assert!(!retries_own_camera(80, 80, 8), "68 + 20 of 80 with 8 in both");
        // The limits: half registered is enough; 15% twice is too many.
        assert!(!retries_own_camera(60, 30, 0));
        assert!(retries_own_camera(60, 29, 0));
        assert!(retries_own_camera(60, 60, 9));
        assert!(!retries_own_camera(60, 60, 8));
    }

    #[test]
    fn a_second_run_without_the_jumps_is_kept_only_when_clean_and_as_large() {
        // 80 registered, 1 far off: 79 without it is as good, 78 is not.
        assert!(keep_second_run(80, 1, 79, 0));
        assert!(keep_second_run(80, 1, 80, 0));
        assert!(!keep_second_run(80, 1, 78, 0));
        // A second run with a jump of its own is not kept, however large.
        assert!(!keep_second_run(80, 1, 80, 1));
        assert!(keep_second_run(60, 3, 57, 0));
    }
}
