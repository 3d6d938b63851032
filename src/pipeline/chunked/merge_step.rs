//! After the windows: their sub-models read as merge pieces, merged natively (again when a
//! piece looked bent and was mapped anew), the frames between keyframes registered into the
//! merged models (leftovers), and one final bundle adjustment per model into the mapper
//! stage's staging folder.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::adjust::{AdjustJob, mean_reproj_error, mean_reproj_error_of};
use super::leftovers::{self, LeftoverReport};
use super::merge::{self, MergeOptions, Piece};
use super::remap::{RemapKind, Suspicion};
use super::scale::ScaleSplit;
use super::stage::{ChunkedReport, ChunkedStage, ContinuityDrop, WindowReport, read_window, stage_err};
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::get_option;
use crate::pipeline::error::{ReconstructError, ws_err};
use crate::process::Cancel;

/// The merge's input: the pieces, and what reading them took out or cut.
pub struct Pieces {
    pub pieces: Vec<Piece>,
    pub continuity_dropped: Vec<ContinuityDrop>,
    pub scale_splits: Vec<ScaleSplit>,
}

/// Reads the windows' sub-models as merge pieces, each without the frames the continuity check
/// drops, and cut at its scale breaks ([`super::scale`]; the runs are pieces `w/s.0`, `w/s.1`, …).
pub fn read_pieces(stage: &ChunkedStage, windows: &[WindowReport]) -> Result<Pieces, ReconstructError> {
    let frame_of = stage.frame_of();
    let mut pieces = Vec::new();
    let mut drops = Vec::new();
    let mut splits = Vec::new();
    for r in windows {
        for (sub, mut m) in read_window(stage, r)? {
            let jumps = super::continuity::jumping_frames(&m, &frame_of, stage.chunk.stride);
            if !jumps.is_empty() {
                let names: Vec<String> = jumps.iter().map(|id| m.images[id].name.clone()).collect();
                tracing::warn!(
                    "chunks: window {} sub-model {sub}: dropped {} frame(s) lying far off their neighbours: {}",
                    r.index,
                    jumps.len(),
                    names.join(", ")
                );
                super::continuity::remove_images(&mut m, &jumps);
                drops.push(ContinuityDrop { window: r.index, sub_model: sub.clone(), frames: names });
            }
            match super::scale::split(&m, &frame_of, r.index, &sub) {
                None => pieces.push(Piece { window: r.index, sub, model: m }),
                Some((runs, split)) => {
                    tracing::warn!(
                        "chunks: window {} sub-model {sub}: cut at its scale breaks into runs {}{}",
                        r.index,
                        split
                            .runs
                            .iter()
                            .map(|x| format!(
                                "{}..{} (median depth {:.3})",
                                x.first,
                                x.last,
                                x.median_depth.unwrap_or(f64::NAN)
                            ))
                            .collect::<Vec<_>>()
                            .join(", "),
                        if split.dropped.is_empty() {
                            String::new()
                        } else {
                            format!("; {} frame(s) of short runs dropped", split.dropped.len())
                        }
                    );
                    for (j, model) in runs.into_iter().enumerate() {
                        pieces.push(Piece { window: r.index, sub: format!("{sub}.{j}"), model });
                    }
                    splits.push(split);
                }
            }
        }
    }
    Ok(Pieces { pieces, continuity_dropped: drops, scale_splits: splits })
}

/// Reads the windows' pieces (the continuity drops and scale cuts into `report`) and merges
/// them; also returns each piece's mean reprojection error, for the remap.
async fn merge_windows(
    stage: &ChunkedStage,
    windows: &[WindowReport],
    max_err: f64,
    report: &mut ChunkedReport,
) -> Result<(Vec<Reconstruction>, merge::MergeReport, Vec<super::remap::PieceError>), ReconstructError> {
    let Pieces { pieces, continuity_dropped, scale_splits } = read_pieces(stage, windows)?;
    // A run over the other keyframes is judged by the frames its mapper placed: the keyframes
    // registered into it by PnP afterwards were never adjusted with it, and fit its points less
    // well (on the 960-frame bench database they took a straight piece, 20 mm from the truth,
    // from 0.28 px to 0.35 px, 1.27x the median piece's).
    let all = stage.windows();
    let mapped: HashMap<usize, std::collections::HashSet<String>> = windows
        .iter()
        .filter(|r| r.other_keyframes)
        .filter_map(|r| Some((r.index, stage.window_names(&stage.run_of(&all, r)?).into_iter().collect())))
        .collect();
    let errors = pieces
        .iter()
        .map(|p| super::remap::PieceError {
            label: format!("{}/{}", p.window, p.sub),
            images: p.model.images.len(),
            mean_reproj_error: match mapped.get(&p.window) {
                Some(names) => mean_reproj_error_of(&p.model, |id| {
                    p.model.images.get(&id).is_some_and(|im| names.contains(&im.name))
                }),
                None => mean_reproj_error(&p.model),
            },
        })
        .collect();
    report.continuity_dropped = continuity_dropped;
    report.scale_splits = scale_splits;
    if pieces.is_empty() {
        return Err(stage_err(format!("none of the {} windows registered any frame", windows.len())));
    }
    let mo = MergeOptions { min_shared: stage.chunk.min_shared, max_reproj_error: max_err, ..Default::default() };
    let task = tokio::task::spawn_blocking(move || merge::merge_pieces(&pieces, &mo));
    let (models, mreport) = task.await.map_err(|e| stage_err(format!("merge: {e}")))?;
    Ok((models, mreport, errors))
}

/// The merge and the final bundle adjustments: writes the models into `out/0..k`.
pub async fn merge_and_adjust(
    stage: &ChunkedStage,
    windows: &[WindowReport],
    out: &Path,
    staging: &Path,
    cancel: &mut Cancel,
    report: &mut ChunkedReport,
) -> Result<(), ReconstructError> {
    let max_err = get_option(&stage.mapper_options, "Mapper.filter_max_reproj_error")
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(super::heuristics::DEFAULT_MAX_REPROJ_ERROR_PX);
    let mut windows = windows.to_vec();
    let (mut models, mut mreport, mut errors) = merge_windows(stage, &windows, max_err, report).await?;
    // Keyframe windows with a piece that looks bent: mapped again over their keyframes moved one
    // frame on, and those still looking bent over every frame, each step merged again (`remap`).
    report.other_keyframes.clear();
    report.every_frame.clear();
    if stage.chunk.stride > 1 {
        let suspects = super::remap::suspect_windows(&mreport, &errors);
        for kind in [RemapKind::OtherKeyframes, RemapKind::EveryFrame] {
            let todo: BTreeMap<usize, Suspicion> = match kind {
                RemapKind::OtherKeyframes => suspects.clone(),
                // Of the windows suspected first, those still suspected after step 1's merge.
                RemapKind::EveryFrame => super::remap::suspect_windows(&mreport, &errors)
                    .into_iter()
                    .filter(|(w, _)| suspects.contains_key(w))
                    .collect(),
            };
            if todo.is_empty() {
                break;
            }
            let remaps = super::remap::remap_windows(stage, &mut windows, &todo, kind, cancel).await?;
            let kept = remaps.iter().any(|r| r.kept);
            match kind {
                RemapKind::OtherKeyframes => report.other_keyframes = remaps,
                RemapKind::EveryFrame => report.every_frame = remaps,
            }
            if kept {
                tracing::info!(
                    "chunks: merge before: {} pieces into {} model(s); merging again",
                    mreport.pieces,
                    models.len()
                );
                (models, mreport, errors) = merge_windows(stage, &windows, max_err, report).await?;
            }
        }
    }
    tracing::info!(
        "chunks: merged {} pieces into {} model(s) in {:.1} s ({} tracks merged, {} split, {} dropped)",
        mreport.pieces,
        models.len(),
        mreport.seconds,
        mreport.tracks_merged,
        mreport.tracks_split,
        mreport.tracks_dropped
    );
    report.merge = Some(mreport);
    std::fs::create_dir_all(out).map_err(ws_err(out))?;
    let leftovers_run = stage.chunk.register_leftovers;
    report.leftovers.clear();
    let mut srcs = Vec::with_capacity(models.len());
    for (k, merged) in models.iter().enumerate() {
        let src = staging.join("merged").join(k.to_string());
        model::write_model_bin(merged, &src).map_err(|e| stage_err(e.to_string()))?;
        srcs.push(src);
    }
    // The frames each model had before the leftover step.
    let merged_names: Vec<HashSet<String>> =
        models.iter().map(|m| m.images.values().map(|im| im.name.clone()).collect()).collect();
    if leftovers_run {
        // Pass 1: each leftover frame into its nearest model; pass 2: what that left, into the
        // nearest other model. Both before any final adjustment, so neither moves a window's pose.
        let first = leftovers::candidates(&models, &stage.names, stage.chunk.frames);
        let offered: Vec<(usize, usize)> =
            first.iter().enumerate().flat_map(|(k, fs)| fs.iter().map(move |&f| (f, k))).collect();
        let reports = register_leftovers(stage, 1, &first, &mut models, &mut srcs, staging, cancel).await?;
        report.leftovers.extend(reports);
        let second = leftovers::second_candidates(&models, &stage.names, stage.chunk.frames, &offered);
        let reports = register_leftovers(stage, 2, &second, &mut models, &mut srcs, staging, cancel).await?;
        report.leftovers.extend(reports);
    }
    if !stage.chunk.final_ba {
        for (k, m) in models.iter_mut().enumerate() {
            merge::filter_observations(m, max_err);
            model::write_model_bin(m, &out.join(k.to_string())).map_err(|e| stage_err(e.to_string()))?;
        }
        return Ok(());
    }
    // Models are independent: J adjust at a time.
    let threads = stage.threads_for(models.len());
    let jobs: Vec<_> = models
        .into_iter()
        .zip(srcs)
        .enumerate()
        .map(|(index, (model, src))| {
            let leftovers: HashSet<String> =
                model.images.values().map(|im| im.name.clone()).filter(|n| !merged_names[index].contains(n)).collect();
            let job = AdjustJob { index, model, src, dst: out.join(index.to_string()), leftovers };
            let (stage, cancel) = (stage.clone(), cancel.clone());
            async move { super::adjust::adjust(&stage, job, threads, max_err, cancel).await }
        })
        .collect();
    let t0 = Instant::now();
    let mut adjusted = super::queue::run_bounded(stage.chunk.parallel, jobs, |_| {}).await?;
    adjusted.sort_by_key(|r| r.model);
    report.final_ba_wall_s = t0.elapsed().as_secs_f64();
    report.final_ba = adjusted;
    Ok(())
}

/// One pass of leftover registration: `candidates[k]` into `models[k]`, whose files are at
/// `srcs[k]`, J models at a time; an extended model is written to `staging/extended[-passN]/k`
/// and `srcs[k]` points there.
async fn register_leftovers(
    stage: &ChunkedStage,
    pass: usize,
    candidates: &[Vec<usize>],
    models: &mut [Reconstruction],
    srcs: &mut [PathBuf],
    staging: &Path,
    cancel: &Cancel,
) -> Result<Vec<LeftoverReport>, ReconstructError> {
    let suffix = if pass == 1 { String::new() } else { format!("-pass{pass}") };
    let threads = stage.threads_for(candidates.iter().filter(|c| !c.is_empty()).count());
    let mut jobs = Vec::new();
    for (k, c) in candidates.iter().enumerate().filter(|(_, c)| !c.is_empty()) {
        let job = leftovers::LeftoverJob {
            model_index: k,
            pass,
            model: std::mem::take(&mut models[k]),
            src: srcs[k].clone(),
            candidates: c.clone(),
            dir: staging.join(format!("leftovers{suffix}")).join(k.to_string()),
            judge_error: !stage.chunk.final_ba,
        };
        let dst = staging.join(format!("extended{suffix}")).join(k.to_string());
        let (stage, cancel) = (stage.clone(), cancel.clone());
        jobs.push(async move {
            let (extended, r) = leftovers::register(&stage, job, threads, cancel).await?;
            let write = dst.clone();
            let extended =
                tokio::task::spawn_blocking(move || model::write_model_bin(&extended, &write).map(|_| extended))
                    .await
                    .map_err(|e| stage_err(format!("leftover frames of model {k}: {e}")))?
                    .map_err(|e| stage_err(e.to_string()))?;
            Ok((k, extended, r, dst))
        });
    }
    let mut done = super::queue::run_bounded(stage.chunk.parallel, jobs, |_| {}).await?;
    done.sort_by_key(|d| d.0);
    let mut reports = Vec::with_capacity(done.len());
    for (k, extended, r, dst) in done {
        models[k] = extended;
        srcs[k] = dst;
        reports.push(r);
    }
    Ok(reports)
}
