//! The frames a reconstruction uses and the map from image file to video frame
//! (`WS/frames.json`). A video is cut with ffmpeg into `WS/images/frame_%06d.jpg`, numbered by
//! the decoded video frame index; a folder of images is used in place (every `stride`-th image
//! in name order, listed for COLMAP in `WS/image_list.txt`).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::manifest::Fingerprint;

pub const FRAMES_JSON: &str = "frames.json";
pub const IMAGE_LIST: &str = "image_list.txt";
/// File extensions taken as images (case-insensitive).
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png", "bmp", "tif", "tiff"];

/// One frame used by the reconstruction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameEntry {
    /// Image name as COLMAP stores it (relative to `image_dir`).
    pub file: String,
    /// Decoded video frame index (for an image folder: the number in the file name, else the
    /// position in name order).
    pub video_frame: usize,
    /// Frame number within the clip (equal to `video_frame` unless a clip offset is known).
    pub clip_frame: usize,
}

/// `WS/frames.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FrameMap {
    /// `video` or `images`.
    pub source: String,
    /// The video the frames were cut from.
    pub video: Option<PathBuf>,
    /// Frame rate of the video (from ffprobe), when cut from a video.
    pub video_fps: Option<f64>,
    /// Folder COLMAP reads images from.
    pub image_dir: PathBuf,
    /// Every `stride`-th frame is used.
    pub stride: usize,
    pub frames: Vec<FrameEntry>,
}

impl FrameMap {
    pub fn read(path: &Path) -> Result<Self, String> {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_json::from_slice(&bytes).map_err(|e| format!("{}: not a frame map: {e}", path.display()))
    }

    /// Video frame index of an image name.
    pub fn video_frame(&self, file: &str) -> Option<usize> {
        self.frames.iter().find(|f| f.file == file).map(|f| f.video_frame)
    }
}

fn is_image(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

/// The image files directly in `dir`, sorted by (frame number, name).
pub fn list_images(dir: &Path) -> Result<Vec<String>, String> {
    let rd = std::fs::read_dir(dir).map_err(|e| format!("image folder {}: {e}", dir.display()))?;
    let mut names = Vec::new();
    for e in rd {
        let e = e.map_err(|e| format!("image folder {}: {e}", dir.display()))?;
        let p = e.path();
        if p.is_file() && is_image(&p) {
            names.push(e.file_name().to_string_lossy().into_owned());
        }
    }
    names.sort_by(|a, b| {
        let fa = crate::poses::frame_index_from_name(a);
        let fb = crate::poses::frame_index_from_name(b);
        fa.cmp(&fb).then_with(|| a.cmp(b))
    });
    Ok(names)
}

/// The frame map of an image folder used in place.
pub fn map_image_folder(dir: &Path, stride: usize) -> Result<FrameMap, String> {
    let names = list_images(dir)?;
    if names.is_empty() {
        return Err(format!(
            "image folder {} has no images (expected files ending in {})",
            dir.display(),
            IMAGE_EXTENSIONS.join(", ")
        ));
    }
    let numbered = names.iter().all(|n| crate::poses::frame_index_from_name(n).is_some());
    let frames = names
        .iter()
        .enumerate()
        .step_by(stride.max(1))
        .map(|(i, n)| {
            let vf = if numbered { crate::poses::frame_index_from_name(n).unwrap_or(i) } else { i };
            FrameEntry { file: n.clone(), video_frame: vf, clip_frame: vf }
        })
        .collect();
    Ok(FrameMap {
        source: "images".into(),
        video: None,
        video_fps: None,
        image_dir: dir.to_path_buf(),
        stride: stride.max(1),
        frames,
    })
}

/// Adds the identity of every listed image (name, size, modification time) to `fp`.
pub fn fingerprint_images(map: &FrameMap, fp: &mut Fingerprint) -> Result<(), String> {
    fp.field(&map.image_dir.display().to_string());
    for f in &map.frames {
        let p = map.image_dir.join(&f.file);
        let md = std::fs::metadata(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        fp.field(&f.file).field(&md.len().to_string()).field(&mtime_ns(&md).to_string());
    }
    Ok(())
}

/// Modification time in nanoseconds since the epoch (0 when unknown).
pub fn mtime_ns(md: &std::fs::Metadata) -> u128 {
    md.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos())
}

/// Frame rate of the first video stream (ffprobe's `avg_frame_rate`, e.g. `30000/1001`).
pub async fn probe_fps(ffprobe: &Path, video: &Path) -> Result<f64, String> {
    let out = tokio::process::Command::new(ffprobe)
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=avg_frame_rate", "-of", "csv=p=0"])
        .arg(video)
        .stdin(std::process::Stdio::null())
        .kill_on_drop(true)
        .output()
        .await
        .map_err(|e| format!("cannot run {}: {e}", ffprobe.display()))?;
    let text = String::from_utf8_lossy(&out.stdout);
    let first = text.lines().next().unwrap_or("").trim();
    let fps = match first.split_once('/') {
        Some((a, b)) => a.parse::<f64>().ok().zip(b.parse::<f64>().ok()).and_then(|(a, b)| (b > 0.0).then(|| a / b)),
        None => first.parse().ok(),
    };
    match fps {
        Some(f) if f.is_finite() && f > 0.0 => Ok(f),
        _ => Err(format!(
            "{}: no video stream with a frame rate (ffprobe said {:?}{})",
            video.display(),
            first,
            if out.status.success() {
                String::new()
            } else {
                format!("; {}", String::from_utf8_lossy(&out.stderr).trim())
            }
        )),
    }
}

/// The ffmpeg arguments cutting every `stride`-th decoded frame of `video` into
/// `out_dir/%06d.jpg` (numbered 0, 1, … in output order).
pub fn ffmpeg_args(video: &Path, stride: usize, out_dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        ["-nostdin", "-hide_banner", "-loglevel", "error", "-y", "-i"].iter().map(|s| s.to_string()).collect();
    v.push(video.display().to_string());
    if stride > 1 {
        v.push("-vf".into());
        v.push(format!("select=not(mod(n\\,{stride}))"));
    }
    v.extend(["-fps_mode", "passthrough", "-q:v", "2", "-start_number", "0"].iter().map(|s| s.to_string()));
    v.push(out_dir.join("%06d.jpg").display().to_string());
    v
}

/// Renames ffmpeg's `%06d.jpg` output into `frame_%06d.jpg` named by video frame index and
/// returns the frame list.
pub fn name_extracted(dir: &Path, stride: usize) -> Result<Vec<FrameEntry>, String> {
    let mut idx: Vec<usize> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))? {
        let e = e.map_err(|e| format!("{}: {e}", dir.display()))?;
        let n = e.file_name().to_string_lossy().into_owned();
        if let Some(i) = n.strip_suffix(".jpg").and_then(|s| s.parse::<usize>().ok()) {
            idx.push(i);
        }
    }
    idx.sort_unstable();
    if idx.is_empty() {
        return Err("ffmpeg wrote no frames".into());
    }
    if idx.iter().enumerate().any(|(k, i)| k != *i) {
        return Err(format!("ffmpeg output in {} is not numbered 0..{}", dir.display(), idx.len()));
    }
    let mut frames = Vec::with_capacity(idx.len());
    // Descending, so that a new name never collides with a not-yet-renamed file.
    for &i in idx.iter().rev() {
        let vf = i * stride.max(1);
        let name = format!("frame_{vf:06}.jpg");
        std::fs::rename(dir.join(format!("{i:06}.jpg")), dir.join(&name))
            .map_err(|e| format!("{}: {e}", dir.display()))?;
        frames.push(FrameEntry { file: name, video_frame: vf, clip_frame: vf });
    }
    frames.reverse();
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn image_folder_order_stride_and_numbers() {
        let d = tempfile::tempdir().unwrap();
        for n in ["frame_000010.jpg", "frame_000002.jpg", "frame_000100.jpg", "notes.txt", "frame_000004.PNG"] {
            std::fs::write(d.path().join(n), b"x").unwrap();
        }
        let m = map_image_folder(d.path(), 2).unwrap();
        let files: Vec<_> = m.frames.iter().map(|f| (f.file.as_str(), f.video_frame)).collect();
        assert_eq!(files, [("frame_000002.jpg", 2), ("frame_000010.jpg", 10)]);
        let e = map_image_folder(&d.path().join("missing"), 1).unwrap_err();
        assert!(e.contains("missing"), "{e}");
        let empty = tempfile::tempdir().unwrap();
        assert!(map_image_folder(empty.path(), 1).unwrap_err().contains("has no images"));
    }

    #[test]
    fn extracted_frames_are_named_by_video_frame() {
        let d = tempfile::tempdir().unwrap();
        for i in 0..4 {
            std::fs::write(d.path().join(format!("{i:06}.jpg")), b"x").unwrap();
        }
        let f = name_extracted(d.path(), 3).unwrap();
        assert_eq!(f.iter().map(|e| e.video_frame).collect::<Vec<_>>(), [0, 3, 6, 9]);
        assert!(d.path().join("frame_000009.jpg").exists() && !d.path().join("000001.jpg").exists());
    }
}
