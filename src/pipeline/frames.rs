//! Video → frames with Ego4D's numbering, and the frame map that records it.
//!
//! Ego4D's VQ3D pipeline (episodic-memory, `VQ3D/camera_pose_estimation`) decodes every frame
//! of a 5 fps clip and writes the `i`-th decoded frame as `color_{i:07d}.jpg`; the annotations'
//! clip frame numbers (`frame_number`, `query_frame`) are these `i`. The 5 fps clip itself is cut
//! from the canonical (30 fps) video by taking the video frames
//! `video_start_frame + i·(video_fps / clip_fps)` for every `i` while that is ≤ `video_end_frame`
//! (VQ2D `convert_videos_to_clips.py`). [`extract`] reproduces both: from a clip video (every
//! decoded frame is a clip frame) and from a canonical video given the clip's metadata
//! ([`ClipMeta`], read from the VQ file `vq_val_vq3d.json`, in [`crate::ego4d::clip`]), selecting
//! decoded frames by index with ffmpeg's `select` filter so that no timestamp rounding can shift
//! a frame.
//!
//! The result is a [`FrameMap`] ([`crate::poses::frame_map`]): file name ↔ clip frame ↔ video
//! frame, written as `frames.json`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io_util;
use crate::process::{self, Spec};

pub use crate::ego4d::clip::ClipMeta;
pub use crate::poses::frame_map::{FRAMES_JSON, FrameEntry, FrameMap, SourceKind, is_image_name};

/// Ego4D's file name pattern for clip frames.
pub const EGO4D_PATTERN: &str = "color_%07d.jpg";

#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not valid JSON: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{path}: {msg}")]
    Metadata { path: PathBuf, msg: String },
    #[error("{0}")]
    Invalid(String),
    #[error("{program} could not be started ({source}); is it installed and on PATH?")]
    Spawn { program: String, source: std::io::Error },
    #[error("{program} failed on {input} ({status}): {tail}")]
    Failed { program: String, input: PathBuf, status: String, tail: String },
    /// Reading the clip metadata or a frame map.
    #[error(transparent)]
    File(#[from] crate::io_util::FileError),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FramesError + '_ {
    move |source| FramesError::Io { path: path.to_path_buf(), source }
}

/// Formats a frame number with a printf-like pattern holding one `%d` / `%0Nd`.
pub fn format_pattern(pattern: &str, n: u64) -> Result<String, FramesError> {
    let bad = || {
        FramesError::Invalid(format!(
            "file name pattern {pattern:?} must contain exactly one %d or %0Nd (e.g. {EGO4D_PATTERN})"
        ))
    };
    let start = pattern.find('%').ok_or_else(bad)?;
    let rest = &pattern[start + 1..];
    let dpos = rest.find('d').ok_or_else(bad)?;
    let spec = &rest[..dpos];
    let width: usize = if spec.is_empty() {
        0
    } else if spec.starts_with('0') && spec[1..].chars().all(|c| c.is_ascii_digit()) && spec.len() > 1 {
        spec[1..].parse().map_err(|_| bad())?
    } else {
        return Err(bad());
    };
    let tail = &rest[dpos + 1..];
    if tail.contains('%') || pattern[..start].contains('%') || tail.contains('/') || pattern[..start].contains('/') {
        return Err(bad());
    }
    Ok(format!("{}{:0width$}{}", &pattern[..start], n, tail))
}

// ---------------------------------------------------------------------------------------------
// Probing and extraction

/// What ffprobe says about a video's first video stream.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VideoInfo {
    pub width: u32,
    pub height: u32,
    /// Average frame rate (`avg_frame_rate`, else `r_frame_rate`).
    pub fps: f64,
    /// Frames in the stream as the container states it (not decoded), when known.
    pub nb_frames: Option<u64>,
    pub duration_s: Option<f64>,
}

fn parse_rate(s: &str) -> Option<f64> {
    let (n, d) = s.split_once('/').unwrap_or((s, "1"));
    let (n, d): (f64, f64) = (n.trim().parse().ok()?, d.trim().parse().ok()?);
    (d != 0.0 && n > 0.0).then_some(n / d)
}

/// Probes `video` with ffprobe.
pub async fn probe(video: &Path) -> Result<VideoInfo, FramesError> {
    if !video.is_file() {
        return Err(FramesError::Io {
            path: video.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "video file not found"),
        });
    }
    let spec = Spec::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .arg("stream=width,height,avg_frame_rate,r_frame_rate,nb_frames,duration")
        .args(["-of", "json"])
        .arg(video);
    let out = process::output(spec).await.map_err(|e| spawn_err("ffprobe", e))?;
    if !out.success() {
        return Err(FramesError::Failed {
            program: "ffprobe".into(),
            input: video.to_path_buf(),
            status: out.describe_status(),
            tail: out.tail_text(8),
        });
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|source| FramesError::Json { path: video.to_path_buf(), source })?;
    let s = v
        .get("streams")
        .and_then(|s| s.get(0))
        .ok_or_else(|| FramesError::Metadata { path: video.to_path_buf(), msg: "has no video stream".into() })?;
    let get_u = |k: &str| s.get(k).and_then(|x| x.as_u64().or_else(|| x.as_str().and_then(|t| t.parse().ok())));
    let rate = |k: &str| s.get(k).and_then(|x| x.as_str()).and_then(parse_rate);
    let (Some(width), Some(height)) = (get_u("width"), get_u("height")) else {
        return Err(FramesError::Metadata { path: video.to_path_buf(), msg: "video stream has no size".into() });
    };
    let fps = rate("avg_frame_rate").or_else(|| rate("r_frame_rate")).ok_or_else(|| FramesError::Metadata {
        path: video.to_path_buf(),
        msg: "video stream has no frame rate".into(),
    })?;
    Ok(VideoInfo {
        width: width as u32,
        height: height as u32,
        fps,
        nb_frames: get_u("nb_frames"),
        duration_s: s.get("duration").and_then(|x| x.as_str()).and_then(|t| t.parse().ok()),
    })
}

/// Whether the video is a clip or a canonical video.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum VideoKind {
    /// A clip when no metadata is given; with metadata, decided by the video's frame rate
    /// (≈ clip_fps → clip, ≈ the canonical fps → canonical).
    #[default]
    Auto,
    Clip,
    Canonical,
}

/// Options of [`extract`].
#[derive(Clone, Debug)]
pub struct ExtractOptions {
    pub video: PathBuf,
    /// Folder that receives the frames (replaced as a whole when extraction succeeds).
    pub images_dir: PathBuf,
    /// Where to write the frame map (`None`: do not write it).
    pub frames_json: Option<PathBuf>,
    /// The clip's metadata (needed for a canonical video; gives video frames for a clip video).
    pub clip: Option<ClipMeta>,
    pub kind: VideoKind,
    /// Keep every `stride`-th clip frame (names keep their clip frame numbers).
    pub stride: u64,
    /// File name pattern with one `%0Nd` (the clip frame number).
    pub pattern: String,
    /// ffmpeg JPEG quality (`-q:v`, 2 = best … 31).
    pub jpeg_quality: u8,
}

impl ExtractOptions {
    /// Ego4D defaults: every frame, `color_%07d.jpg`.
    pub fn new(video: impl Into<PathBuf>, images_dir: impl Into<PathBuf>) -> Self {
        ExtractOptions {
            video: video.into(),
            images_dir: images_dir.into(),
            frames_json: None,
            clip: None,
            kind: VideoKind::Auto,
            stride: 1,
            pattern: EGO4D_PATTERN.to_string(),
            jpeg_quality: 2,
        }
    }
}

/// Decides clip vs canonical from the options and the probed frame rate.
pub fn resolve_kind(opts: &ExtractOptions, info: &VideoInfo) -> Result<SourceKind, FramesError> {
    match (opts.kind, &opts.clip) {
        (VideoKind::Clip, _) => Ok(SourceKind::Clip),
        (VideoKind::Canonical, Some(_)) => Ok(SourceKind::Canonical),
        (VideoKind::Canonical, None) => Err(FramesError::Invalid(
            "a canonical video needs the clip's metadata (--clip-uid and --vq-metadata)".into(),
        )),
        (VideoKind::Auto, None) => Ok(SourceKind::Clip),
        (VideoKind::Auto, Some(c)) => {
            let near = |a: f64, b: f64| (a - b).abs() <= 0.02 * b.max(1.0);
            if near(info.fps, c.clip_fps) {
                Ok(SourceKind::Clip)
            } else if near(info.fps, f64::from(c.video_fps)) {
                Ok(SourceKind::Canonical)
            } else {
                Err(FramesError::Invalid(format!(
                    "{}: frame rate {:.3} matches neither the clip's {} fps nor the canonical {} fps of clip {}; \
                     say which it is with --kind clip|canonical",
                    opts.video.display(),
                    info.fps,
                    c.clip_fps,
                    c.video_fps,
                    c.clip_uid
                )))
            }
        }
    }
}

async fn ffmpeg_major() -> Option<u32> {
    let out = process::output(Spec::new("ffmpeg").arg("-version")).await.ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let v = text.split_whitespace().nth(2)?;
    let digits: String = v.trim_start_matches('n').chars().take_while(|c| c.is_ascii_digit()).collect();
    digits.parse().ok()
}

/// Cuts `opts.video` into frames named by clip frame; returns (and writes, if asked) the map.
pub async fn extract(opts: &ExtractOptions) -> Result<FrameMap, FramesError> {
    if opts.stride == 0 {
        return Err(FramesError::Invalid("stride must be ≥ 1".into()));
    }
    if !(2..=31).contains(&opts.jpeg_quality) {
        return Err(FramesError::Invalid(format!("JPEG quality {} must be in 2..=31", opts.jpeg_quality)));
    }
    format_pattern(&opts.pattern, 0)?;
    let info = probe(&opts.video).await?;
    let kind = resolve_kind(opts, &info)?;

    // Which decoded frames to keep: `first + k·step` for k < count (count None = to the end).
    let (first, step, count) = match (kind, &opts.clip) {
        (SourceKind::Canonical, Some(c)) => {
            let n = c.num_clip_frames().div_ceil(opts.stride);
            (c.video_start_frame, c.step() * opts.stride, Some(n))
        }
        (SourceKind::Clip, Some(c)) => (0, opts.stride, Some(c.num_clip_frames().div_ceil(opts.stride))),
        _ => (0, opts.stride, None),
    };
    let select = if first == 0 && step == 1 {
        None
    } else {
        Some(format!("select='gte(n\\,{first})*not(mod(n-{first}\\,{step}))'"))
    };

    let staging = io_util::staging_dir(&opts.images_dir).map_err(io_err(&opts.images_dir))?;
    let result = run_ffmpeg(opts, select.as_deref(), count, &staging).await;
    let map = match result {
        Ok(()) => finish(opts, kind, &info, count, &staging),
        Err(e) => Err(e),
    };
    match map {
        Ok(map) => {
            io_util::commit_dir(&staging, &opts.images_dir).map_err(io_err(&opts.images_dir))?;
            if let Some(p) = &opts.frames_json {
                map.write(p)?;
            }
            Ok(map)
        }
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            Err(e)
        }
    }
}

async fn run_ffmpeg(
    opts: &ExtractOptions,
    select: Option<&str>,
    count: Option<u64>,
    staging: &Path,
) -> Result<(), FramesError> {
    let mut spec = Spec::new("ffmpeg").args(["-nostdin", "-hide_banner", "-loglevel", "error", "-i"]).arg(&opts.video);
    spec = spec.args(["-map", "0:v:0"]);
    if let Some(s) = select {
        spec = spec.args(["-vf", s]);
    }
    // Every selected decoded frame becomes one file: no duplication or dropping by timestamps.
    if ffmpeg_major().await.is_some_and(|m| m >= 5) {
        spec = spec.args(["-fps_mode", "passthrough"]);
    } else {
        spec = spec.args(["-vsync", "0"]);
    }
    if let Some(n) = count {
        spec = spec.arg("-frames:v").arg(n.to_string());
    }
    spec = spec.arg("-q:v").arg(opts.jpeg_quality.to_string());
    spec = spec.args(["-start_number", "0", "-f", "image2"]).arg(staging.join("%09d.jpg"));
    tracing::debug!("running {}", spec.command_line());
    let done = process::run(&spec, None, |_, _| {}).await.map_err(|e| spawn_err("ffmpeg", e))?;
    if !done.success() {
        return Err(FramesError::Failed {
            program: "ffmpeg".into(),
            input: opts.video.clone(),
            status: done.describe_status(),
            tail: done.tail_text(8),
        });
    }
    Ok(())
}

/// A child that could not be run (or waited for) as a frames error.
fn spawn_err(program: &str, e: process::ProcessError) -> FramesError {
    let source = match e {
        process::ProcessError::Spawn { source, .. } | process::ProcessError::Wait { source, .. } => source,
        other => std::io::Error::other(other.to_string()),
    };
    FramesError::Spawn { program: program.into(), source }
}

/// Renames the sequential ffmpeg output to clip-frame names and builds the map.
fn finish(
    opts: &ExtractOptions,
    kind: SourceKind,
    info: &VideoInfo,
    count: Option<u64>,
    staging: &Path,
) -> Result<FrameMap, FramesError> {
    let mut produced: Vec<(u64, PathBuf)> = Vec::new();
    for e in std::fs::read_dir(staging).map_err(io_err(staging))? {
        let p = e.map_err(io_err(staging))?.path();
        let idx = p.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u64>().ok());
        if let Some(i) = idx {
            produced.push((i, p));
        }
    }
    produced.sort();
    if produced.is_empty() {
        return Err(FramesError::Invalid(format!(
            "{}: no frame was decoded{}",
            opts.video.display(),
            if kind == SourceKind::Canonical {
                " in the clip's range (is the video shorter than the clip start?)"
            } else {
                ""
            }
        )));
    }
    if produced.iter().enumerate().any(|(k, (i, _))| *i != k as u64) {
        return Err(FramesError::Invalid(format!(
            "{}: ffmpeg wrote a non-contiguous frame sequence",
            staging.display()
        )));
    }
    let mut frames = Vec::with_capacity(produced.len());
    for (k, path) in &produced {
        let clip_frame = k * opts.stride;
        let file = format_pattern(&opts.pattern, clip_frame)?;
        std::fs::rename(path, staging.join(&file)).map_err(io_err(path))?;
        let video_frame = opts.clip.as_ref().map(|c| c.video_frame(clip_frame));
        frames.push(FrameEntry { file, clip_frame, video_frame });
    }
    let missing_at_end = count.map_or(0, |n| n.saturating_sub(frames.len() as u64));
    if missing_at_end > 0 {
        tracing::warn!(
            "{}: the video ended {missing_at_end} kept frame(s) before the clip's last frame",
            opts.video.display()
        );
    }
    Ok(FrameMap {
        version: 1,
        kind,
        source: opts.video.clone(),
        images_dir: opts.images_dir.clone(),
        pattern: opts.pattern.clone(),
        clip: opts.clip.clone(),
        stride: opts.stride,
        width: Some(info.width),
        height: Some(info.height),
        missing_at_end,
        frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns() {
        assert_eq!(format_pattern(EGO4D_PATTERN, 861).unwrap(), "color_0000861.jpg");
        assert_eq!(format_pattern("frame_%06d.jpg", 3).unwrap(), "frame_000003.jpg");
        assert_eq!(format_pattern("%d.png", 12).unwrap(), "12.png");
        for bad in ["color.jpg", "a%5d.jpg", "%07d_%07d.jpg", "x/%07d.jpg", "%s.jpg"] {
            assert!(format_pattern(bad, 1).is_err(), "{bad}");
        }
    }

    #[test]
    fn rates() {
        assert_eq!(parse_rate("30000/1001").map(|r| (r * 1000.0).round()), Some(29970.0));
        assert_eq!(parse_rate("5/1"), Some(5.0));
        assert_eq!(parse_rate("0/0"), None);
    }
}
