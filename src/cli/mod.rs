//! Command-line arguments: one module per subcommand, each with its `Args` and a `run` that
//! calls the library and returns the process exit code.

use clap::{Parser, Subcommand};

pub mod batch;
pub mod compare;
pub mod convert;
pub mod demo;
pub mod evaluate;
pub mod frames;
pub mod inspect;
pub mod intrinsics;
pub mod localize;
pub mod profiles;
pub mod reconstruct;
pub mod register;
pub mod synth;
pub mod values;

#[derive(Parser, Debug)]
#[command(
    name = "vq3d-colmap",
    version,
    about = "Camera poses for egocentric video with COLMAP, and Ego4D VQ3D answers from them"
)]
pub struct Cli {
    /// More log output (RUST_LOG overrides).
    #[arg(long, short, global = true)]
    pub verbose: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Summarise a COLMAP model, a sparse/ folder of sub-models, or a database.db.
    Inspect(inspect::Args),
    /// Rewrite a COLMAP model as .bin or .txt, in COLMAP 3.8's or ≥ 3.12's layout.
    Convert(convert::Args),
    /// Generate a synthetic egocentric clip with exact ground truth.
    Synth(synth::Args),
    /// Run COLMAP (features, sequential matching, mapper) on a video or a folder of frames.
    Reconstruct(reconstruct::Args),
    /// List the named COLMAP option sets.
    Profiles(profiles::Args),
    /// Register every sub-model into the world frame of reference poses.
    Register(register::Args),
    /// Answer VQ3D queries: the 3D position of each query object.
    Localize(localize::Args),
    /// Score VQ3D predictions (Succ, Succ*, L2, angle, QwP).
    Evaluate(evaluate::Args),
    /// Compare two sets of poses (COLMAP models, pose files, TUM trajectories).
    Compare(compare::Args),
    /// Run the pipeline over many clips.
    Batch(batch::Args),
    /// Reproduce the method's result on a generated clip, in minutes.
    Demo(demo::Args),
    /// Cut a video into frames with Ego4D's numbering.
    Frames(frames::Args),
    /// Estimate fisheye intrinsics from windows of sharp frames.
    Intrinsics(intrinsics::Args),
}

pub async fn run(cli: Cli) -> anyhow::Result<u8> {
    match cli.command {
        Command::Inspect(a) => inspect::run(a).await,
        Command::Convert(a) => convert::run(a).await,
        Command::Synth(a) => synth::run(a).await,
        Command::Reconstruct(a) => reconstruct::run(a).await,
        Command::Profiles(a) => profiles::run(a).await,
        Command::Register(a) => register::run(a).await,
        Command::Localize(a) => localize::run(a).await,
        Command::Evaluate(a) => evaluate::run(a).await,
        Command::Compare(a) => compare::run(a).await,
        Command::Batch(a) => batch::run(a).await,
        Command::Demo(a) => demo::run(a).await,
        Command::Frames(a) => frames::run(a).await,
        Command::Intrinsics(a) => intrinsics::run(a).await,
    }
}
