//! `vq3d-colmap localize`: answer VQ3D queries (the 3D position of each query object) from the
//! VQ2D response tracks, camera poses, depth and intrinsics; writes the annotation file with the
//! predictions both evaluation scripts read.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::poses::PoseTable;
use crate::vq3d::annotations::AnnotationFile;
use crate::vq3d::depth::DepthStore;
use crate::vq3d::intrinsics::Intrinsics;
use crate::vq3d::localize::{
    ClipData, DepthSource, FrameChoice, LocalizeError, Options, SfmIndex, localize_annotations, submission,
};
use crate::vq3d::tracks::{Predictions, Vq2dJoin};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// VQ3D annotations (Ego4D layout, e.g. `vq3d_val.json` or a clip's `annotations.json`).
    #[arg(long)]
    pub annotations: PathBuf,
    /// VQ2D response-track predictions (`{dataset_uids, predicted_response_track}`).
    #[arg(long)]
    pub tracks: PathBuf,
    /// Poses: any pose file with rotations and frame numbers (docs/poses.md: the npy pair, the
    /// authors' JSON, ours, a COLMAP model, a TUM trajectory). A folder with one sub-folder per
    /// clip uid is read per clip.
    #[arg(long)]
    pub poses: PathBuf,
    /// Depth maps (`*.pfm` in millimetres or `*.npy` in metres, frame number in the name); a
    /// folder with one sub-folder per clip uid is read per clip. Needed for `--depth-source map`.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Camera: a COLMAP model folder / `cameras.txt`, a camera JSON, or Ego4D's
    /// `scan_to_intrinsics` JSON (RADIAL_FISHEYE per scan and resolution).
    #[arg(long)]
    pub intrinsics: PathBuf,
    /// The results file to write (the annotations plus predictions).
    #[arg(long)]
    pub out: PathBuf,
    /// Which track frame(s) answer: the latest posed one, or an aggregate over all of them.
    #[arg(long, value_enum, default_value_t = FrameChoice::Last)]
    pub frame: FrameChoice,
    /// Where the depth along the ray comes from.
    #[arg(long, value_enum, default_value_t = DepthSource::Map)]
    pub depth_source: DepthSource,
    /// Less common inputs and outputs.
    #[command(flatten)]
    pub more: Box<MoreArgs>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug)]
pub struct MoreArgs {
    /// Frame size `WxH` to pick among several resolutions of a scan's intrinsics.
    #[arg(long, value_parser = parse_wxh)]
    pub resolution: Option<(u64, u64)>,
    /// A registered COLMAP model (folder, or a `sparse/`-like folder of sub-models) for
    /// `--depth-source sfm`; its points must be in the world frame of the poses, in metres
    /// (`register` writes such models under `models/`).
    #[arg(long)]
    pub sfm_model: Option<PathBuf>,
    /// Use every pose, not only those that passed the producer's filter (`good` flag).
    #[arg(long)]
    pub all_poses: bool,
    /// Use no pose `register --fill-gaps` interpolated: not for a query frame (such a query then
    /// has no query-frame pose, reason `query_frame_interpolated_excluded`), nor for a track
    /// whose frames have no real pose (by default it answers from them, `track_pose_interpolated`).
    #[arg(long)]
    pub no_interpolated: bool,
    /// Minimum angle between two track rays for `--depth-source triangulate` (degrees).
    #[arg(long, default_value_t = 2.0)]
    pub min_ray_angle_deg: f64,
    /// VQ2D queries (`vq_val.json` layout): with `--vq2d-annot` and `--mapping`, finds each VQ3D
    /// query's query frame and `dataset_uid` when the annotations do not carry them.
    #[arg(long, requires = "mapping")]
    pub vq2d_queries: Option<PathBuf>,
    /// VQ2D annotation records with `dataset_uid` (`val_annot.json` layout).
    #[arg(long, requires = "vq2d_queries")]
    pub vq2d_annot: Option<PathBuf>,
    /// The VQ2D → VQ3D query mapping (`mapping_vq2d_to_vq3d_queries_annotations_*.json`).
    #[arg(long, requires = "vq2d_queries")]
    pub mapping: Option<PathBuf>,
    /// Also write the test server's layout (`pred_3d_vec_world`, `pred_3d_vec_query_frame`,
    /// `query_frame_pose` per query set) to this file.
    #[arg(long)]
    pub submission: Option<PathBuf>,
}

fn parse_wxh(s: &str) -> Result<(u64, u64), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(|| format!("'{s}': expected WxH, e.g. 1920x1080"))?;
    Ok((
        w.parse().map_err(|_| format!("'{w}' is not a width"))?,
        h.parse().map_err(|_| format!("'{h}' is not a height"))?,
    ))
}

/// `base/clip_uid` when it exists, else `base`.
fn per_clip(base: &Path, clip: &str) -> PathBuf {
    let p = base.join(clip);
    if p.is_dir() { p } else { base.to_path_buf() }
}

fn read_poses(base: &Path, clip: &str) -> Result<PoseTable, String> {
    let p = per_clip(base, clip);
    let is_egoloc_multi = p.is_file() && p.extension().is_some_and(|e| e == "json");
    PoseTable::read_any(&p, is_egoloc_multi.then_some(clip)).or_else(|e| {
        // A single-clip authors' JSON under another name: read it without naming the clip.
        if is_egoloc_multi { PoseTable::read_any(&p, None).map_err(|_| e.to_string()) } else { Err(e.to_string()) }
    })
}

/// The registered model(s) for the `sfm` depth source.
fn read_models(dir: &Path) -> anyhow::Result<Vec<crate::colmap::model::Reconstruction>> {
    let models = crate::colmap::model::read_sparse(dir).with_context(|| format!("reading {}", dir.display()))?;
    Ok(models.into_iter().map(|(_, r)| r).collect())
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    if args.depth_source == DepthSource::Map && args.depth.is_none() {
        anyhow::bail!("--depth-source map needs --depth DIR (depth maps per frame)");
    }
    if args.depth_source == DepthSource::Sfm && args.more.sfm_model.is_none() {
        anyhow::bail!("--depth-source sfm needs --sfm-model DIR (a registered COLMAP model)");
    }
    let mut file = AnnotationFile::read(&args.annotations)?;
    let tracks = Predictions::read(&args.tracks)?;
    let intrinsics = Intrinsics::read(&args.intrinsics)?;
    let join = match (&args.more.vq2d_queries, &args.more.mapping) {
        (Some(q), Some(m)) => {
            let j = Vq2dJoin::build(&file, q, args.more.vq2d_annot.as_deref(), m)?;
            tracing::info!("VQ2D join: {:?}", j.report);
            Some(j)
        }
        _ => None,
    };
    let sfm = match &args.more.sfm_model {
        Some(dir) if args.depth_source == DepthSource::Sfm => {
            let recs = read_models(dir)?;
            Some(std::sync::Arc::new(SfmIndex::new(&recs)))
        }
        _ => None,
    };
    let opts = Options {
        frame: args.frame,
        depth_source: args.depth_source,
        good_only: !args.more.all_poses,
        min_ray_angle_deg: args.more.min_ray_angle_deg,
        use_interpolated: !args.more.no_interpolated,
    };
    let summary = localize_annotations(&mut file, &tracks, join.as_ref(), &opts, |clip, scan| {
        let poses = match read_poses(&args.poses, clip) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!("clip {clip}: no poses: {e}");
                return Ok(Err(format!("poses: {e}")));
            }
        };
        let camera = match intrinsics.camera(scan, args.more.resolution) {
            Ok(c) => c.clone(),
            Err(e) => {
                return Err(LocalizeError::Clip {
                    clip: clip.into(),
                    msg: format!("{}: {e}", args.intrinsics.display()),
                });
            }
        };
        let depth = match (&args.depth, args.depth_source) {
            (Some(d), DepthSource::Map) => Some(DepthStore::open(&per_clip(d, clip))?),
            _ => None,
        };
        Ok(Ok(ClipData { poses, camera, depth, sfm: sfm.clone() }))
    })?;
    file.write(&args.out).with_context(|| format!("writing {}", args.out.display()))?;
    if let Some(s) = &args.more.submission {
        crate::io_util::write_json_atomic(s, &submission(&file)).with_context(|| format!("writing {}", s.display()))?;
    }
    if args.json {
        let mut v = serde_json::to_value(&summary)?;
        if let Some(j) = &join {
            v["vq2d_join"] = serde_json::to_value(&j.report)?;
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{} queries: {} answered ({} with a query-frame pose), {} unanswered",
            summary.total,
            summary.answered,
            summary.with_query_pose,
            summary.total - summary.answered
        );
        for (src, n) in &summary.by_source {
            println!("  depth from {src}: {n}");
        }
        for (why, n) in &summary.unanswered {
            println!("  unanswered, {why}: {n}");
        }
        if summary.with_interpolated_query_pose > 0 {
            println!("  query-frame pose interpolated: {}", summary.with_interpolated_query_pose);
        }
        if summary.with_interpolated_track_pose > 0 {
            println!("  track poses interpolated: {}", summary.with_interpolated_track_pose);
        }
        for (code, n) in &summary.reasons {
            println!("  without a full answer, {code}: {n}");
        }
        println!("wrote {}", args.out.display());
    }
    Ok(0)
}
