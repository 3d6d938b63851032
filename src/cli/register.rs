//! `vq3d-colmap register`: every COLMAP sub-model into the world frame of reference poses.

use std::path::PathBuf;

use crate::register::{self, FrameIndex, Method, Prefer, Reference, ReferenceFilter, RegisterOptions};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A COLMAP `sparse/` folder of sub-models (0/, 1/, …) or one model folder (bin or txt).
    #[arg(long)]
    pub model: PathBuf,
    /// Reference world poses: the Ego4D npy pair (folder or cameras_pnp_triangulation.npy), the
    /// authors' pose JSON, our poses JSON, a COLMAP model folder, or `name X Y Z` centre lines.
    #[arg(long)]
    pub reference: PathBuf,
    /// Output folder (poses.json, the npy pair, egoloc_poses.json, registration.json, models/).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "sim3")]
    pub method: Method,
    /// Inlier threshold on camera-centre error, metres in the world frame.
    #[arg(long, default_value_t = 0.25)]
    pub max_error: f64,
    /// Inlier threshold on rotation error, degrees (skipped for centres-only references).
    #[arg(long, default_value_t = 10.0)]
    pub max_rotation_error: f64,
    /// Which reference poses to use: those that passed the reference's filter, or all.
    #[arg(long, value_enum, default_value = "good")]
    pub reference_filter: ReferenceFilter,
    /// Which pose to keep for frames posed by both the reference and a sub-model.
    #[arg(long, value_enum, default_value = "reference")]
    pub prefer: Prefer,
    /// The frame map `reconstruct` writes (WS/frames.json); default: frame index from the names.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Number of video frames in the outputs (default: from the reference and the models).
    #[arg(long)]
    pub num_frames: Option<usize>,
    /// Clip uid for egoloc_poses.json (and to pick a clip from a multi-clip authors' JSON).
    #[arg(long)]
    pub clip_uid: Option<String>,
    /// RANSAC seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Interpolate a pose for the frames of every gap of at most N unposed frames between two
    /// posed frames of the same sub-model (or of the reference); `--fill-gaps` alone: N = 4
    /// (docs/register.md). Marked `source: "interpolated"` in the outputs.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = register::gaps::DEFAULT_FILL_GAPS_ARG)]
    pub fill_gaps: Option<usize>,
    /// With `--fill-gaps`: how the poses move between a gap's ends. `cubic` keeps the velocity
    /// of the posed frames just outside the gap (a head turn that starts or stops inside it);
    /// `linear` is SLERP and a straight line (docs/register.md has both measured).
    #[arg(long, value_enum, default_value_t = register::gaps::GapMotion::Cubic, requires = "fill_gaps")]
    pub gap_motion: register::gaps::GapMotion,
    /// With `--fill-gaps`: also pose the frames of longer gaps (fast head turns) that share a
    /// verified image pair with a frame of a sub-model, from this reconstruction's COLMAP
    /// database (WS/database.db; docs/register.md). Marked like interpolated frames.
    #[arg(long, requires = "fill_gaps")]
    pub database: Option<PathBuf>,
    /// Metric depth maps of the clip's frames (`.npy` metres or `.pfm`, frame number in the
    /// name; `localize --depth`'s folder): a sub-model with only one or two common frames, or
    /// collinear ones, is placed by a common frame's reference pose and the scale its depth map
    /// gives (docs/register.md), when every common frame agrees.
    #[arg(long, value_name = "DIR")]
    pub depth: Option<PathBuf>,
    /// Print registration.json to stdout instead of the summary table.
    #[arg(long)]
    pub json: bool,
    /// Files of the registered models in models/: `3.8` (cameras, images, points3D; what COLMAP
    /// 3.8–3.11 read) or `3.12` (plus rigs and frames; COLMAP ≥ 3.12, 4.x, pycolmap). Default:
    /// the layout each model was read in.
    #[arg(long, value_parser = super::convert::parse_layout)]
    pub write_format: Option<crate::colmap::model::ModelLayout>,
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    use anyhow::Context;
    let frames = match &args.frames {
        Some(p) => FrameIndex::read(p)?,
        None => FrameIndex::new(),
    };
    let reference = Reference::read(&args.reference, args.clip_uid.as_deref(), &frames)
        .with_context(|| format!("reading the reference poses {}", args.reference.display()))?;
    let models = register::read_models(&args.model)?;
    let opts = RegisterOptions {
        method: args.method,
        max_error: args.max_error,
        max_rotation_error_deg: args.max_rotation_error,
        reference_filter: args.reference_filter,
        prefer: args.prefer,
        num_frames: args.num_frames,
        seed: args.seed,
        fill_gaps: args.fill_gaps.unwrap_or(0),
        gap_motion: args.gap_motion,
    };
    let pairs = match &args.database {
        Some(db) => Some(
            register::pairs::PairMatches::read(db, &frames)
                .with_context(|| format!("reading the verified pairs of {}", db.display()))?,
        ),
        None => None,
    };
    let mut depth = match &args.depth {
        Some(d) => Some(
            crate::vq3d::depth::DepthStore::open(d)
                .with_context(|| format!("reading the depth maps in {}", d.display()))?,
        ),
        None => None,
    };
    let reg = register::register_with_pairs(&models, &reference, &frames, &opts, pairs.as_ref(), depth.as_mut())?;
    let clip = args.clip_uid.clone().or_else(|| reference.clip_uid.clone()).unwrap_or_else(|| "clip".into());
    register::write_outputs_as(&reg, &models, &args.out, &clip, args.write_format)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reg)?);
    } else {
        print!("{}", register::summary_table(&reg));
        println!("outputs in {}", args.out.display());
    }
    Ok(0)
}
