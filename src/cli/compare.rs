//! `vq3d-colmap compare`: another SfM's poses against real COLMAP (or ground truth).

use std::path::PathBuf;

use crate::compare::{self, Align, CompareOptions, LoadOptions, read_side};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Reference side: a COLMAP model or sparse/ folder (bin or txt), our poses JSON, the Ego4D
    /// npy pair (folder or cameras_pnp_triangulation.npy), or a TUM trajectory.
    pub a: PathBuf,
    /// The side compared against A (same formats); it is aligned into A's frame.
    pub b: PathBuf,
    #[arg(long, value_enum, default_value = "sim3")]
    pub align: Align,
    /// Robust alignment: RANSAC with this inlier threshold on centre distance (A's units).
    #[arg(long)]
    pub max_error: Option<f64>,
    /// Frame delta for the relative pose error.
    #[arg(long, default_value_t = 1)]
    pub delta: usize,
    /// Write a top-down SVG plot of both trajectories.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Write every matched frame's errors as CSV.
    #[arg(long)]
    pub per_frame: Option<PathBuf>,
    /// Frames per second for TUM timestamps (frame = round(t·fps)).
    #[arg(long)]
    pub tum_fps: Option<f64>,
    /// Unit name of A's coordinates in the plot and text (`m` for metric references).
    #[arg(long, default_value = "m")]
    pub unit: String,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    use anyhow::Context;
    let lo = LoadOptions { tum_fps: args.tum_fps };
    let a = read_side(&args.a, &lo).with_context(|| format!("reading A ({})", args.a.display()))?;
    let b = read_side(&args.b, &lo).with_context(|| format!("reading B ({})", args.b.display()))?;
    let opts = CompareOptions { align: args.align, max_error: args.max_error, delta: args.delta, seed: 0 };
    let report = compare::compare(&a, &b, &opts)?;
    if report.posed_in_both == 0 {
        anyhow::bail!(
            "no frame is posed in both {} and {} (matched by image name and by video frame index)",
            args.a.display(),
            args.b.display()
        );
    }
    if let Some(p) = &args.per_frame {
        compare::write_per_frame_csv(&report, p).with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.plot {
        let svg = crate::report::svg::trajectory_svg(&compare::plot(&report, &args.unit));
        crate::io_util::write_bytes_atomic(p, svg.as_bytes()).with_context(|| format!("writing {}", p.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", compare::summary_text(&report));
    }
    Ok(0)
}
