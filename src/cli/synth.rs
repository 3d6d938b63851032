//! `vq3d-colmap synth`: generate a synthetic egocentric clip with exact ground truth.

use std::path::PathBuf;

use crate::synth::{DepthFormat, Preset, SynthCameraModel, SynthOptions};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder (created; an earlier synth output there is replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// A named set of options: `hard` adds segments on which COLMAP fails (fast head turns,
    /// bare surfaces, occluders, exposure jumps, blur) and predicted-depth errors. Options
    /// given explicitly override it.
    #[arg(long, value_enum, default_value = "default")]
    pub preset: Preset,
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    #[arg(long, default_value_t = 5.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, value_enum, default_value = "PINHOLE")]
    pub camera_model: SynthCameraModel,
    /// Fraction of frames with motion blur along the image motion [default: 0; hard 0.1].
    #[arg(long)]
    pub blur_fraction: Option<f64>,
    /// Breaks that split COLMAP's model: a close-up of a bare surface, then a new room.
    #[arg(long, default_value_t = 0)]
    pub breaks: usize,
    /// After its breaks the walk returns to rooms already seen (A → B → A …; needs --breaks ≥ 2).
    #[arg(long)]
    pub revisits: bool,
    /// Per-frame exposure change: gain uniform in 1 ± X [default: 0; hard 0.08].
    #[arg(long)]
    pub exposure_jitter: Option<f64>,
    /// Fast head turns (60–110° whips, blurred) per 100 frames [default: 0; hard 2].
    #[arg(long)]
    pub fast_turns: Option<f64>,
    /// Glances at a bare surface (2–4 frames) per 100 frames [default: 0; hard 2].
    #[arg(long)]
    pub bare_glances: Option<f64>,
    /// Near-camera occluders crossing the view per 100 frames [default: 0; hard 2].
    #[arg(long)]
    pub occluders: Option<f64>,
    /// Exposure jumps per 100 frames [default: 0; hard 2].
    #[arg(long)]
    pub exposure_jumps: Option<f64>,
    /// Monocular-depth-network errors in the depth maps: per-frame scale bias (±6%·X), relative
    /// noise (±3%·X), edges blurred over 2·X px; 0 = true depth [default: 0; hard 1].
    #[arg(long)]
    pub depth_error: Option<f64>,
    /// Number of VQ3D queries.
    #[arg(long, default_value_t = 3)]
    pub queries: usize,
    /// Fraction of frames the simulated baseline poses.
    #[arg(long, default_value_t = 0.15)]
    pub baseline_coverage: f64,
    /// Baseline position noise (metres, per axis).
    #[arg(long, default_value_t = 0.05)]
    pub baseline_noise_m: f64,
    /// Baseline rotation noise (degrees).
    #[arg(long, default_value_t = 1.0)]
    pub baseline_noise_deg: f64,
    /// Fraction of baseline poses that are gross outliers.
    #[arg(long, default_value_t = 0.2)]
    pub baseline_outliers: f64,
    /// Noise on the predicted response-track boxes (pixels, standard deviation).
    #[arg(long, default_value_t = 0.0)]
    pub track_noise_px: f64,
    /// Probability that a predicted response-track frame is missing.
    #[arg(long, default_value_t = 0.0)]
    pub track_miss: f64,
    /// n×n supersampling for anti-aliasing.
    #[arg(long, default_value_t = 2)]
    pub supersample: usize,
    #[arg(long, default_value_t = 95)]
    pub jpeg_quality: u8,
    #[arg(long, value_enum, default_value = "both")]
    pub depth_format: DepthFormat,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

impl Args {
    /// The options: defaults, then the preset's, then those given explicitly.
    pub fn options(&self) -> SynthOptions {
        let mut o = SynthOptions {
            frames: self.frames,
            width: self.width,
            height: self.height,
            fps: self.fps,
            seed: self.seed,
            camera_model: self.camera_model,
            breaks: self.breaks,
            revisits: self.revisits,
            queries: self.queries,
            baseline_coverage: self.baseline_coverage,
            baseline_noise_m: self.baseline_noise_m,
            baseline_noise_deg: self.baseline_noise_deg,
            baseline_outliers: self.baseline_outliers,
            track_noise_px: self.track_noise_px,
            track_miss: self.track_miss,
            supersample: self.supersample,
            jpeg_quality: self.jpeg_quality,
            depth_format: self.depth_format,
            ..SynthOptions::default()
        };
        self.preset.apply(&mut o);
        let explicit = [
            (self.blur_fraction, &mut o.blur_fraction),
            (self.exposure_jitter, &mut o.exposure_jitter),
            (self.fast_turns, &mut o.fast_turns),
            (self.bare_glances, &mut o.bare_glances),
            (self.occluders, &mut o.occluders),
            (self.exposure_jumps, &mut o.exposure_jumps),
            (self.depth_error, &mut o.depth_error),
        ];
        for (given, field) in explicit {
            if let Some(v) = given {
                *field = v;
            }
        }
        o
    }
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let opts = args.options();
    let out = args.out.clone();
    let start = std::time::Instant::now();
    let summary = tokio::task::spawn_blocking(move || crate::synth::generate(&opts, &out)).await??;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "wrote {} frames to {} in {:.1} s: clip {}, path {:.2} m, {} queries, {} breaks, baseline {} posed ({} good)",
            summary.frames,
            summary.out.display(),
            start.elapsed().as_secs_f64(),
            summary.clip_uid,
            summary.path_length_m,
            summary.queries,
            summary.breaks.len(),
            summary.baseline_posed,
            summary.baseline_good
        );
    }
    Ok(0)
}
