//! `vq3d-colmap intrinsics`: fisheye intrinsics from windows of sharp frames (Ego4D's step 1),
//! written in the `scan_to_intrinsics.json` layout.

use std::path::PathBuf;

use anyhow::Context;

use crate::ego4d::intrinsics::{ScanIntrinsicsFile, resolution_key};
use crate::pipeline::intrinsics::{self, IntrinsicsOptions, REPORT_JSON, WindowMatcher};

#[derive(clap::Args, Debug)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["video", "images"])))]
pub struct Args {
    /// A video; its frames are cut into WS/images with Ego4D's numbering.
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// A folder of frames (used in place, in name order).
    #[arg(long)]
    pub images: Option<PathBuf>,
    /// Working folder: per-window COLMAP runs under WS/windows/, the report WS/intrinsics_report.json.
    #[arg(long)]
    pub workspace: PathBuf,
    /// Write the median here in the scan_to_intrinsics.json layout (an existing file of that
    /// layout is updated: only this scan and resolution change).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Scan uid to file the result under (default: the video's or folder's name).
    #[arg(long)]
    pub scan: Option<String>,
    /// A frame is sharp when its variance of the Laplacian is above this (Ego4D: 100).
    #[arg(long, default_value_t = 100.0, value_parser = super::values::non_negative)]
    pub threshold: f64,
    /// …and at least this fraction of the median variance of its neighbours (0 = Ego4D's rule,
    /// the absolute threshold alone).
    #[arg(long, default_value_t = 0.5, value_parser = super::values::non_negative)]
    pub relative_threshold: f64,
    /// Neighbours on each side for that median.
    #[arg(long, default_value_t = 10)]
    pub sharpness_radius: usize,
    /// Frames per window (Ego4D: 11).
    #[arg(long, default_value_t = 11)]
    pub window: usize,
    /// Shortest window worth a COLMAP run.
    #[arg(long, default_value_t = 5)]
    pub min_window: usize,
    /// Take every K-th frame of a sharp run into a window (wider baseline; all frames in between
    /// are sharp too).
    #[arg(long, default_value_t = 1)]
    pub frame_step: usize,
    /// At most this many windows (spread over the clip).
    #[arg(long, default_value_t = 5)]
    pub max_windows: usize,
    /// A window counts when at least this many of its frames register.
    #[arg(long, default_value_t = 5)]
    pub min_registered: usize,
    /// A window counts when its model has at least this many 3D points.
    #[arg(long, default_value_t = 50)]
    pub min_points: usize,
    /// A window counts when its mean reprojection error is at most this × the best window's.
    #[arg(long, default_value_t = 2.0)]
    pub max_error_ratio: f64,
    /// With three or more windows left, a window counts when its f is within this fraction of
    /// their median f.
    #[arg(long, default_value_t = 0.25)]
    pub max_focal_deviation: f64,
    #[arg(long, value_enum, default_value_t = WindowMatcher::Exhaustive)]
    pub matcher: WindowMatcher,
    /// SiftExtraction.max_image_size.
    #[arg(long)]
    pub max_image_size: Option<u32>,
    /// SiftExtraction.max_num_features.
    #[arg(long)]
    pub max_num_features: Option<u32>,
    /// Threads for COLMAP (default: all).
    #[arg(long, value_parser = super::values::count)]
    pub threads: Option<usize>,
    /// Starting focal length in pixels (default: COLMAP's 1.2·max(W, H)).
    #[arg(long)]
    pub initial_focal: Option<f64>,
    /// Score the frames and pick the windows, run no COLMAP (the report shows the choice).
    #[arg(long)]
    pub dry_run: bool,
    /// Print the whole report as JSON.
    #[arg(long)]
    pub json: bool,
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let scan = args.scan.clone().unwrap_or_else(|| {
        let p = args.video.as_ref().or(args.images.as_ref()).expect("clap requires one");
        let stem = if args.video.is_some() { p.file_stem() } else { p.file_name() };
        stem.map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scan".into())
    });
    let mut o = IntrinsicsOptions::new(&args.workspace, scan);
    o.video = args.video.clone();
    o.images = args.images.clone();
    o.threshold = args.threshold;
    o.relative_threshold = args.relative_threshold;
    o.sharpness_radius = args.sharpness_radius;
    o.dry_run = args.dry_run;
    o.window = args.window;
    o.min_window = args.min_window;
    o.frame_step = args.frame_step;
    o.max_windows = args.max_windows;
    o.min_registered = args.min_registered;
    o.min_points = args.min_points;
    o.max_error_ratio = args.max_error_ratio;
    o.max_focal_deviation = args.max_focal_deviation;
    o.matcher = args.matcher;
    o.max_image_size = args.max_image_size;
    o.max_num_features = args.max_num_features;
    o.threads = args.threads;
    o.initial_focal = args.initial_focal;
    // Check an existing output file before spending minutes in COLMAP.
    let existing = match &args.out {
        Some(p) if p.exists() => {
            Some(ScanIntrinsicsFile::read(p).context("the --out file exists but cannot be updated")?)
        }
        _ => None,
    };
    let report = intrinsics::estimate(&o).await?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} of {} frames sharp (variance of Laplacian > {}), {} window(s), {:.1} s",
            report.frames.iter().filter(|f| f.sharp).count(),
            report.frames.len(),
            report.threshold,
            report.windows.len(),
            report.seconds
        );
        for w in &report.windows {
            let span = format!("{} … {}", w.frames[0], w.frames[w.frames.len() - 1]);
            match (&w.intrinsics, &w.failure) {
                (Some(i), None) => println!(
                    "  window {:2} {span}: {}/{} registered, f {:.3} cx {:.1} cy {:.1} k1 {:.5} k2 {:.5}",
                    w.index,
                    w.registered,
                    w.frames.len(),
                    i.f,
                    i.cx,
                    i.cy,
                    i.k1,
                    i.k2
                ),
                (_, Some(f)) => println!("  window {:2} {span}: not used: {f}", w.index),
                _ => {}
            }
        }
        match &report.median {
            Some(m) => println!(
                "median {} {}: f {:.3} cx {:.1} cy {:.1} k1 {:.5} k2 {:.5}",
                report.scan,
                resolution_key(report.width, report.height),
                m.f,
                m.cx,
                m.cy,
                m.k1,
                m.k2
            ),
            None => println!("no window gave an estimate"),
        }
        println!("report: {}", args.workspace.join(REPORT_JSON).display());
    }
    if args.dry_run {
        return Ok(0);
    }
    if report.median.is_none() {
        anyhow::bail!("no window gave an estimate; see {}", args.workspace.join(REPORT_JSON).display());
    }
    if let Some(out) = &args.out {
        let mut file = existing.unwrap_or_default();
        for (scan, res) in report.to_scan_file().scans {
            file.scans.entry(scan).or_default().extend(res);
        }
        file.write(out)?;
        if !args.json {
            println!("wrote {}", out.display());
        }
    }
    Ok(0)
}
