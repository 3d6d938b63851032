//! `vq3d-colmap frames`: cut a clip video, or a canonical video given the clip's VQ metadata,
//! into frames numbered like Ego4D (`color_%07d.jpg` = clip frame), and write `frames.json`.

use std::path::PathBuf;

use anyhow::Context;

use crate::pipeline::frames::{self, ClipMeta, ExtractOptions, FRAMES_JSON, VideoKind};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The video: an Ego4D clip (5 fps) or a canonical video (with --clip-uid/--vq-metadata).
    #[arg(long)]
    pub video: PathBuf,
    /// Output folder: frames go to OUT/images/, the frame map to OUT/frames.json.
    #[arg(long)]
    pub out: PathBuf,
    /// The clip to cut (its uid in the VQ metadata file).
    #[arg(long, requires = "vq_metadata")]
    pub clip_uid: Option<String>,
    /// Ego4D VQ metadata (`vq_val.json`, `vq_val_vq3d.json`, …) holding the clip's timing.
    #[arg(long, requires = "clip_uid")]
    pub vq_metadata: Option<PathBuf>,
    /// Whether --video is the clip or the canonical video (auto: by its frame rate).
    #[arg(long, value_enum, default_value_t = VideoKind::Auto)]
    pub kind: VideoKind,
    /// Frame rate of the canonical video (default: from the metadata's frames and seconds).
    #[arg(long)]
    pub video_fps: Option<u32>,
    /// Keep every K-th clip frame (files keep their clip frame numbers).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub stride: u64,
    /// File name pattern, one %0Nd for the clip frame.
    #[arg(long, default_value = frames::EGO4D_PATTERN)]
    pub pattern: String,
    /// ffmpeg JPEG quality, 2 (best) … 31.
    #[arg(long, default_value_t = 2)]
    pub jpeg_quality: u8,
    /// Print the frame map summary as JSON.
    #[arg(long)]
    pub json: bool,
}

pub async fn run(args: Args) -> anyhow::Result<u8> {
    let clip = match (&args.clip_uid, &args.vq_metadata) {
        (Some(uid), Some(path)) => Some(ClipMeta::read(path, uid, args.video_fps)?),
        _ => None,
    };
    let mut opts = ExtractOptions::new(&args.video, args.out.join("images"));
    opts.frames_json = Some(args.out.join(FRAMES_JSON));
    opts.clip = clip;
    opts.kind = args.kind;
    opts.stride = args.stride;
    opts.pattern = args.pattern.clone();
    opts.jpeg_quality = args.jpeg_quality;
    let map =
        frames::extract(&opts).await.with_context(|| format!("extracting frames from {}", args.video.display()))?;
    let first = map.frames.first();
    let last = map.frames.last();
    let summary = serde_json::json!({
        "frames": map.frames.len(),
        "kind": map.kind,
        "images_dir": map.images_dir,
        "frames_json": args.out.join(FRAMES_JSON),
        "first": first,
        "last": last,
        "missing_at_end": map.missing_at_end,
        "width": map.width,
        "height": map.height,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let range = |e: Option<&frames::FrameEntry>| {
            e.map(|e| match e.video_frame {
                Some(v) => format!("{} (clip frame {}, video frame {v})", e.file, e.clip_frame),
                None => format!("{} (clip frame {})", e.file, e.clip_frame),
            })
            .unwrap_or_default()
        };
        println!(
            "{} frames into {} ({:?}): {} … {}",
            map.frames.len(),
            map.images_dir.display(),
            map.kind,
            range(first),
            range(last)
        );
        if map.missing_at_end > 0 {
            println!("warning: the video ended {} frame(s) before the clip's end", map.missing_at_end);
        }
    }
    Ok(0)
}
