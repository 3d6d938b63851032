//! The final bundle adjustment of each merged model: `colmap bundle_adjuster` (or pycolmap's
//! global adjustment), then the merge's reprojection check over the adjusted model and the
//! removal of leftover frames that fit it poorly ([`remove_poor_leftovers`]). Models are
//! independent, so `--parallel-chunks` of them adjust at a time ([`super::queue`]): on the
//! 1,920-frame bench clip the 24 merged models took 41–50 s one after another, most of them
//! too small (under COLMAP's 50,000 residuals) for its solver to use a second thread.

use std::collections::HashSet;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::stage::{ChunkedStage, stage_err};
use super::{leftovers, merge};
use crate::colmap::model::{self, Reconstruction};
use crate::colmap::profile::set_option;
use crate::colmap::runner::RunnerError;
use crate::pipeline::error::{ReconstructError, ws_err};
use crate::process::Cancel;

/// One final bundle adjustment.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BundleAdjustmentReport {
    pub model: usize,
    pub images: usize,
    pub wall_s: f64,
    /// Mean reprojection error (pixels) over all observations, before and after.
    pub mean_reproj_error_before: Option<f64>,
    pub mean_reproj_error_after: Option<f64>,
    /// Observations and points removed by the final reprojection check.
    pub observations_dropped: usize,
    pub points_dropped: usize,
    /// Frames the leftover step registered that fit the adjusted model's points much worse than
    /// the model's own frames nearest them, removed after the adjustment
    /// ([`super::leftovers::poorly_fitting`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub leftovers_dropped_for_error: Vec<String>,
    pub log: PathBuf,
}

/// One merged model to adjust: model `index`, whose files are at `src`, into `dst`.
pub struct AdjustJob {
    pub index: usize,
    pub model: Reconstruction,
    pub src: PathBuf,
    pub dst: PathBuf,
    /// The frames the leftover step added to the model (judged after the adjustment).
    pub leftovers: HashSet<String>,
}

/// Adjusts one merged model with `threads` threads (the pycolmap engine; COLMAP 3.8's
/// `bundle_adjuster` has no thread option), drops the observations above `max_err` pixels
/// after it, and writes the result to `job.dst`.
pub async fn adjust(
    stage: &ChunkedStage,
    job: AdjustJob,
    threads: usize,
    max_err: f64,
    mut cancel: Cancel,
) -> Result<BundleAdjustmentReport, ReconstructError> {
    let AdjustJob { index: k, model: m, src, dst, leftovers } = job;
    std::fs::create_dir_all(&dst).map_err(ws_err(&dst))?;
    // The mapper's `Mapper.*` options and `bundle_adjuster`'s: the CLI runs the latter, pycolmap
    // adjusts with the mapper's global schedule, the latter moved onto it ([`crate::engine::Op::Adjust`]).
    let mut options: Vec<(String, String)> =
        stage.mapper_options.iter().filter(|(k, _)| k.starts_with("Mapper.")).cloned().collect();
    if stage.engine.caps().adjust_threads {
        set_option(&mut options, "Mapper.num_threads", threads.to_string());
    }
    options.extend(stage.ba_options.iter().cloned());
    set_option(&mut options, "input_path", src.display().to_string());
    set_option(&mut options, "output_path", dst.display().to_string());
    let log = stage.ws.join("logs").join(format!("bundle_adjuster_{k}.log"));
    let name = format!("bundle_adjuster_{k}");
    let run = stage
        .run_child(name, "", crate::engine::Op::Adjust, options, m.images.len() as u64, &log, &mut cancel)
        .await?
        .map_err(|e| match e {
            RunnerError::Cancelled { .. } => ReconstructError::Runner(e),
            other => stage_err(format!("final bundle adjustment of model {k}: {other}")),
        })?;
    // Reading, checking and writing a model is CPU work: off the runtime's threads.
    let names = stage.names.clone();
    let task = tokio::task::spawn_blocking(move || -> Result<BundleAdjustmentReport, ReconstructError> {
        let mut adjusted = model::read_model(&dst).map_err(|e| stage_err(format!("bundle_adjuster output: {e}")))?;
        let before = mean_reproj_error(&m);
        let (obs, pts) = merge::filter_observations(&mut adjusted, max_err);
        let poor_names = remove_poor_leftovers(&mut adjusted, &leftovers, &names);
        if !poor_names.is_empty() {
            tracing::info!(
                "chunks: model {k}: {} leftover frame(s) removed after the adjustment for their reprojection error",
                poor_names.len()
            );
        }
        let after = mean_reproj_error(&adjusted);
        model::write_model_bin(&adjusted, &dst).map_err(|e| stage_err(e.to_string()))?;
        tracing::info!(
            "chunks: model {k}: bundle adjustment {:.1} s, mean reprojection error {:.3} -> {:.3} px",
            run.wall_s,
            before.unwrap_or(f64::NAN),
            after.unwrap_or(f64::NAN)
        );
        Ok(BundleAdjustmentReport {
            model: k,
            images: adjusted.images.len(),
            wall_s: run.wall_s,
            mean_reproj_error_before: before,
            mean_reproj_error_after: after,
            observations_dropped: obs,
            points_dropped: pts,
            leftovers_dropped_for_error: poor_names,
            log,
        })
    });
    task.await.map_err(|e| stage_err(format!("final bundle adjustment of model {k}: {e}")))?
}

/// Removes from `adjusted` the frames of `leftovers` (the leftover step's, by name) that fit its
/// points poorly ([`leftovers::poorly_fitting`], against the model's own frames nearest them in
/// `names`' clip order) and returns their names, sorted. Judged here, on the model as adjusted
/// with them, rather than before: see [`leftovers::MAX_ERROR_RATIO`].
pub fn remove_poor_leftovers(
    adjusted: &mut Reconstruction,
    leftovers: &HashSet<String>,
    names: &[String],
) -> Vec<String> {
    if leftovers.is_empty() {
        return Vec::new();
    }
    let own: HashSet<String> =
        adjusted.images.values().map(|im| im.name.clone()).filter(|n| !leftovers.contains(n)).collect();
    let poor = leftovers::poorly_fitting(adjusted, &own, &super::stage::frame_positions(names));
    let mut out: Vec<String> = poor.iter().map(|id| adjusted.images[id].name.clone()).collect();
    out.sort();
    super::continuity::remove_images(adjusted, &poor);
    out
}

/// Mean reprojection error over every observation that projects.
pub fn mean_reproj_error(m: &Reconstruction) -> Option<f64> {
    mean_reproj_error_of(m, |_| true)
}

/// [`mean_reproj_error`] over the observations of the images `counted` accepts.
pub fn mean_reproj_error_of(m: &Reconstruction, counted: impl Fn(u32) -> bool) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for p in m.points3d.values() {
        for e in p.track.iter().filter(|t| counted(t.image_id)).filter_map(|t| merge::observation_error(m, &p.xyz, t)) {
            sum += e;
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_leftover_that_fits_worse_than_its_neighbours_is_removed_after_the_adjustment() {
        // Twelve frames seeing one wall; frames 0 and 11 came from the leftover step.
        let mut m = merge::tests::scene(12);
        let names: Vec<String> = (0..12).map(|i| format!("{i:04}.jpg")).collect();
        let leftovers: HashSet<String> = ["0000.jpg", "0011.jpg"].iter().map(|s| s.to_string()).collect();
        // Both fit as well as the rest: nothing goes.
        assert!(remove_poor_leftovers(&mut m.clone(), &leftovers, &names).is_empty());
        // Frame 11 placed 5 cm sideways (about 2.5 px off, 18x the others): it goes, with its
        // observations; frame 0 and the model's own frames stay.
        m.images.get_mut(&12).unwrap().cam_from_world.translation.x += 0.05;
        let mut a = m.clone();
        assert_eq!(remove_poor_leftovers(&mut a, &leftovers, &names), vec!["0011.jpg".to_string()]);
        assert_eq!(a.images.len(), 11);
        assert!(a.points3d.values().all(|p| p.track.iter().all(|t| t.image_id != 12)));
        // A frame of the model's own as far off is not this check's to remove, and with no
        // leftover frames nothing is judged.
        let own_only: HashSet<String> = ["0000.jpg".to_string()].into();
        assert!(remove_poor_leftovers(&mut m.clone(), &own_only, &names).is_empty());
        assert!(remove_poor_leftovers(&mut m.clone(), &HashSet::new(), &names).is_empty());
    }
}
