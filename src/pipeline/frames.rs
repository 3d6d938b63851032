//! Video → frames with Ego4D's numbering, and the frame map that records it.
//!
//! Ego4D's VQ3D pipeline (episodic-memory, `VQ3D/camera_pose_estimation`) decodes every frame
//! of a 5 fps clip and writes the `i`-th decoded frame as `color_{i:07d}.jpg`; the annotations'
//! clip frame numbers (`frame_number`, `query_frame`) are these `i`. The 5 fps clip itself is cut
//! from the canonical (30 fps) video by taking the video frames
//! `video_start_frame + i·(video_fps / clip_fps)` for every `i` while that is ≤ `video_end_frame`
//! (VQ2D `convert_videos_to_clips.py`). [`extract`] reproduces both: from a clip video (every
//! decoded frame is a clip frame) and from a canonical video given the clip's metadata
//! ([`ClipMeta`], read from the VQ file `vq_val_vq3d.json`), selecting decoded frames by index
//! with ffmpeg's `select` filter so that no timestamp rounding can shift a frame.
//!
//! The result is a [`FrameMap`]: file name ↔ clip frame ↔ video frame, written as `frames.json`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io_util;
use crate::process::{self, Spec};

/// Ego4D's file name pattern for clip frames.
pub const EGO4D_PATTERN: &str = "color_%07d.jpg";
/// The file name of the frame map inside a workspace or output folder.
pub const FRAMES_JSON: &str = "frames.json";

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
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FramesError + '_ {
    move |source| FramesError::Io { path: path.to_path_buf(), source }
}

// ---------------------------------------------------------------------------------------------
// Clip metadata (the VQ file)

/// One clip's timing from Ego4D's VQ metadata (`videos[].clips[]` of `vq_<split>.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClipMeta {
    pub clip_uid: String,
    pub video_uid: String,
    /// Frame rate of the (5 fps) clip the annotations count in.
    pub clip_fps: f64,
    /// Frame rate of the canonical video, an integer as Ego4D's tools use it.
    pub video_fps: u32,
    /// First canonical-video frame of the clip (clip frame 0).
    pub video_start_frame: u64,
    /// Last canonical-video frame the clip may take (inclusive).
    pub video_end_frame: u64,
    pub clip_start_frame: Option<u64>,
    pub clip_end_frame: Option<u64>,
}

impl ClipMeta {
    /// Canonical-video frames per clip frame (6 for 30 fps → 5 fps).
    pub fn step(&self) -> u64 {
        (f64::from(self.video_fps) / self.clip_fps).round() as u64
    }

    /// Number of clip frames: `i = 0, 1, …` while `video_start_frame + i·step ≤ video_end_frame`.
    pub fn num_clip_frames(&self) -> u64 {
        (self.video_end_frame - self.video_start_frame) / self.step() + 1
    }

    /// The canonical-video frame of clip frame `clip_frame`.
    pub fn video_frame(&self, clip_frame: u64) -> u64 {
        self.video_start_frame + clip_frame * self.step()
    }

    /// The clip frame of canonical-video frame `video_frame`, or an error when that video frame
    /// is before the clip, after it, or between two clip frames.
    pub fn clip_frame(&self, video_frame: u64) -> Result<u64, FramesError> {
        let step = self.step();
        if video_frame < self.video_start_frame || video_frame > self.video_end_frame {
            return Err(FramesError::Invalid(format!(
                "clip {}: video frame {video_frame} is outside the clip (video frames {}..={})",
                self.clip_uid, self.video_start_frame, self.video_end_frame
            )));
        }
        let off = video_frame - self.video_start_frame;
        if !off.is_multiple_of(step) {
            return Err(FramesError::Invalid(format!(
                "clip {}: video frame {video_frame} is not a clip frame (clip frames are every {step}th video \
                 frame from {})",
                self.clip_uid, self.video_start_frame
            )));
        }
        Ok(off / step)
    }

    fn check(&self, path: &Path) -> Result<(), FramesError> {
        let bad = |msg: String| Err(FramesError::Metadata { path: path.to_path_buf(), msg });
        if !(self.clip_fps.is_finite() && self.clip_fps > 0.0) {
            return bad(format!("clip {}: clip_fps {} must be > 0", self.clip_uid, self.clip_fps));
        }
        if self.video_fps == 0 {
            return bad(format!("clip {}: video fps must be > 0", self.clip_uid));
        }
        let ratio = f64::from(self.video_fps) / self.clip_fps;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio.round() < 1.0 {
            return bad(format!(
                "clip {}: video fps {} is not a multiple of clip_fps {} (Ego4D requires it)",
                self.clip_uid, self.video_fps, self.clip_fps
            ));
        }
        if self.video_end_frame < self.video_start_frame {
            return bad(format!(
                "clip {}: video_end_frame {} < video_start_frame {}",
                self.clip_uid, self.video_end_frame, self.video_start_frame
            ));
        }
        Ok(())
    }

    /// Every clip in a VQ metadata file, in file order.
    pub fn read_all(path: &Path, video_fps: Option<u32>) -> Result<Vec<ClipMeta>, FramesError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let root: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| FramesError::Json { path: path.to_path_buf(), source })?;
        let meta_err = |msg: String| FramesError::Metadata { path: path.to_path_buf(), msg };
        let videos = root
            .get("videos")
            .and_then(|v| v.as_array())
            .ok_or_else(|| meta_err("expected a top-level \"videos\" array (Ego4D VQ metadata layout)".into()))?;
        let mut out = Vec::new();
        for (vi, video) in videos.iter().enumerate() {
            let video_uid = video.get("video_uid").and_then(|v| v.as_str()).unwrap_or_default().to_string();
            let Some(clips) = video.get("clips").and_then(|c| c.as_array()) else {
                return Err(meta_err(format!("videos[{vi}] ({video_uid}): expected a \"clips\" array")));
            };
            for (ci, clip) in clips.iter().enumerate() {
                let at = format!("videos[{vi}].clips[{ci}]");
                let Some(clip_uid) = clip.get("clip_uid").and_then(|v| v.as_str()) else {
                    // Ego4D has clips with a null uid (nothing was cut for them); skip those.
                    continue;
                };
                let num = |key: &str| -> Result<f64, FramesError> {
                    clip.get(key)
                        .and_then(|v| v.as_f64())
                        .ok_or_else(|| meta_err(format!("{at} (clip {clip_uid}): missing number \"{key}\"")))
                };
                let frame = |key: &str| -> Result<u64, FramesError> {
                    let v = num(key)?;
                    if v < 0.0 || v.fract() != 0.0 {
                        return Err(meta_err(format!("{at} (clip {clip_uid}): \"{key}\" = {v} is not a frame number")));
                    }
                    Ok(v as u64)
                };
                let opt_frame = |key: &str| clip.get(key).and_then(|v| v.as_u64());
                let vsf = frame("video_start_frame")?;
                let vef = frame("video_end_frame")?;
                let fps = match video_fps {
                    Some(f) => f,
                    None => {
                        // The canonical frame rate from the clip's own span, as an integer like
                        // Ego4D's tools (`int(fps)`); the seconds carry rounding (−0.0123 s).
                        let secs = num("video_end_sec")? - num("video_start_sec")?;
                        if secs <= 0.0 { 30 } else { ((vef - vsf) as f64 / secs).round().max(1.0) as u32 }
                    }
                };
                let meta = ClipMeta {
                    clip_uid: clip_uid.to_string(),
                    video_uid: video_uid.clone(),
                    clip_fps: num("clip_fps")?,
                    video_fps: fps,
                    video_start_frame: vsf,
                    video_end_frame: vef,
                    clip_start_frame: opt_frame("clip_start_frame"),
                    clip_end_frame: opt_frame("clip_end_frame"),
                };
                meta.check(path)?;
                out.push(meta);
            }
        }
        Ok(out)
    }

    /// The clip `clip_uid` of a VQ metadata file (error naming the file and a close uid if absent).
    pub fn read(path: &Path, clip_uid: &str, video_fps: Option<u32>) -> Result<ClipMeta, FramesError> {
        let all = Self::read_all(path, video_fps)?;
        if let Some(m) = all.iter().find(|m| m.clip_uid == clip_uid) {
            return Ok(m.clone());
        }
        let close = all
            .iter()
            .map(|m| (strsim::levenshtein(&m.clip_uid, clip_uid), &m.clip_uid))
            .min()
            .filter(|(d, _)| *d <= clip_uid.len() / 3)
            .map(|(_, u)| format!(" (did you mean {u}?)"))
            .unwrap_or_default();
        Err(FramesError::Metadata {
            path: path.to_path_buf(),
            msg: format!("no clip with clip_uid {clip_uid:?} among its {} clips{close}", all.len()),
        })
    }
}

// ---------------------------------------------------------------------------------------------
// The frame map

/// One extracted frame.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameEntry {
    /// File name inside the images folder.
    pub file: String,
    /// Ego4D clip frame (the index poses and annotations use).
    pub clip_frame: u64,
    /// Canonical-video frame, when the clip's metadata is known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video_frame: Option<u64>,
}

/// What the frames were taken from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SourceKind {
    /// A clip video: decoded frame `i` is clip frame `i`.
    Clip,
    /// A canonical video cut with the clip's metadata.
    Canonical,
    /// A folder of frames, numbered by the digits in their names.
    Images,
}

/// The map clip frame ↔ video frame ↔ file name (`frames.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameMap {
    pub version: u32,
    pub kind: SourceKind,
    /// The video (or folder) the frames come from.
    pub source: PathBuf,
    /// The folder holding the frame files.
    pub images_dir: PathBuf,
    pub pattern: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<ClipMeta>,
    /// Every `stride`-th clip frame was kept.
    pub stride: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    /// Clip frames the metadata promised but the video did not have (it ended early).
    #[serde(default)]
    pub missing_at_end: u64,
    pub frames: Vec<FrameEntry>,
}

impl FrameMap {
    pub fn read(path: &Path) -> Result<FrameMap, FramesError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let map: FrameMap =
            serde_json::from_str(&text).map_err(|source| FramesError::Json { path: path.to_path_buf(), source })?;
        let mut seen = std::collections::HashSet::new();
        for f in &map.frames {
            if !seen.insert(f.file.as_str()) {
                return Err(FramesError::Metadata {
                    path: path.to_path_buf(),
                    msg: format!("file {} listed twice", f.file),
                });
            }
        }
        Ok(map)
    }

    pub fn write(&self, path: &Path) -> Result<(), FramesError> {
        io_util::write_json_atomic(path, self).map_err(io_err(path))
    }

    /// The entry of a file name (a path is reduced to its file name).
    pub fn by_file(&self, name: &str) -> Option<&FrameEntry> {
        let file = name.rsplit(['/', '\\']).next().unwrap_or(name);
        self.frames.iter().find(|f| f.file == file)
    }

    pub fn by_clip_frame(&self, clip_frame: u64) -> Option<&FrameEntry> {
        self.frames.iter().find(|f| f.clip_frame == clip_frame)
    }

    pub fn by_video_frame(&self, video_frame: u64) -> Option<&FrameEntry> {
        self.frames.iter().find(|f| f.video_frame == Some(video_frame))
    }

    /// A map for a folder of existing frames: each image's clip frame is the last run of digits
    /// in its name (`color_0000861.jpg` → 861, `frame_000123.jpg` → 123); with `clip` the video
    /// frame is filled in too.
    pub fn from_images_dir(dir: &Path, clip: Option<&ClipMeta>) -> Result<FrameMap, FramesError> {
        let mut frames = Vec::new();
        for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
            let e = e.map_err(io_err(dir))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if !is_image_name(&name) {
                continue;
            }
            let Some(idx) = crate::poses::frame_index_from_name(&name) else {
                return Err(FramesError::Metadata {
                    path: dir.to_path_buf(),
                    msg: format!("image {name} has no frame number in its name"),
                });
            };
            let idx = idx as u64;
            frames.push(FrameEntry { file: name, clip_frame: idx, video_frame: clip.map(|c| c.video_frame(idx)) });
        }
        frames.sort_by(|a, b| (a.clip_frame, &a.file).cmp(&(b.clip_frame, &b.file)));
        if let Some(w) = frames.windows(2).find(|w| w[0].clip_frame == w[1].clip_frame) {
            return Err(FramesError::Metadata {
                path: dir.to_path_buf(),
                msg: format!("{} and {} have the same frame number {}", w[0].file, w[1].file, w[0].clip_frame),
            });
        }
        let (width, height) = match frames.first() {
            Some(f) => {
                image::image_dimensions(dir.join(&f.file)).map(|(w, h)| (Some(w), Some(h))).unwrap_or((None, None))
            }
            None => (None, None),
        };
        Ok(FrameMap {
            version: 1,
            kind: SourceKind::Images,
            source: dir.to_path_buf(),
            images_dir: dir.to_path_buf(),
            pattern: String::new(),
            clip: clip.cloned(),
            stride: 1,
            width,
            height,
            missing_at_end: 0,
            frames,
        })
    }
}

/// True for the file extensions COLMAP reads as images here.
pub fn is_image_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    [".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff"].iter().any(|e| lower.ends_with(e)) && !name.starts_with('.')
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

    fn meta() -> ClipMeta {
        ClipMeta {
            clip_uid: "c".into(),
            video_uid: "v".into(),
            clip_fps: 5.0,
            video_fps: 30,
            video_start_frame: 54000,
            video_end_frame: 68400,
            clip_start_frame: Some(0),
            clip_end_frame: Some(14400),
        }
    }

    #[test]
    fn clip_and_video_frames() {
        let m = meta();
        assert_eq!(m.step(), 6);
        assert_eq!(m.num_clip_frames(), 2401);
        assert_eq!(m.video_frame(547), 57282);
        assert_eq!(m.clip_frame(57282).unwrap(), 547);
        assert!(m.clip_frame(57283).unwrap_err().to_string().contains("not a clip frame"));
        assert!(m.clip_frame(53999).unwrap_err().to_string().contains("outside the clip"));
        assert!(m.clip_frame(68406).is_err());
        assert_eq!(m.clip_frame(68400).unwrap(), 2400);
    }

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

    #[test]
    fn metadata_errors_name_the_clip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("vq.json");
        std::fs::write(
            &p,
            r#"{"videos":[{"video_uid":"v","clips":[{"clip_uid":"abc","clip_fps":7.0,"video_start_frame":0,
            "video_end_frame":300,"video_start_sec":0,"video_end_sec":10}]}]}"#,
        )
        .unwrap();
        let e = ClipMeta::read(&p, "abc", None).unwrap_err().to_string();
        assert!(e.contains("abc") && e.contains("not a multiple"), "{e}");
        std::fs::write(&p, r#"{"videos":[{"video_uid":"v","clips":[{"clip_uid":"abc","clip_fps":5.0}]}]}"#).unwrap();
        let e = ClipMeta::read(&p, "abc", None).unwrap_err().to_string();
        assert!(e.contains("video_start_frame") && e.contains("vq.json"), "{e}");
        std::fs::write(
            &p,
            r#"{"videos":[{"video_uid":"v","clips":[{"clip_uid":"abcdef","clip_fps":5.0,"video_start_frame":0,
            "video_end_frame":300,"video_start_sec":0,"video_end_sec":10}]}]}"#,
        )
        .unwrap();
        let e = ClipMeta::read(&p, "abcdeg", None).unwrap_err().to_string();
        assert!(e.contains("did you mean abcdef"), "{e}");
        assert_eq!(ClipMeta::read(&p, "abcdef", None).unwrap().video_fps, 30);
    }
}
