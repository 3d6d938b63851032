//! Ego4D's VQ clip metadata and frame numbering. The annotations count frames of a 5 fps clip
//! (`frame_number`, `query_frame`); the clip is cut from the canonical (30 fps) video by taking
//! the video frames `video_start_frame + i·(video_fps / clip_fps)` for every `i` while that is
//! ≤ `video_end_frame` (VQ2D `convert_videos_to_clips.py`). [`ClipMeta`] holds one clip's
//! timing, read from the VQ file (`vq_<split>.json`, `videos[].clips[]`), and converts between
//! the two numberings.

use std::path::Path;

use serde::{Deserialize, Serialize};

/// Reading the VQ metadata failed (which file, which clip, what was expected).
pub type ClipError = crate::io_util::FileError;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ClipError + '_ {
    ClipError::io(path)
}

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
    pub fn clip_frame(&self, video_frame: u64) -> Result<u64, String> {
        let step = self.step();
        if video_frame < self.video_start_frame || video_frame > self.video_end_frame {
            return Err(format!(
                "clip {}: video frame {video_frame} is outside the clip (video frames {}..={})",
                self.clip_uid, self.video_start_frame, self.video_end_frame
            ));
        }
        let off = video_frame - self.video_start_frame;
        if !off.is_multiple_of(step) {
            return Err(format!(
                "clip {}: video frame {video_frame} is not a clip frame (clip frames are every {step}th video \
                 frame from {})",
                self.clip_uid, self.video_start_frame
            ));
        }
        Ok(off / step)
    }

    fn check(&self, path: &Path) -> Result<(), ClipError> {
        let bad = |msg: String| Err(ClipError::Format { path: path.to_path_buf(), msg });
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
    pub fn read_all(path: &Path, video_fps: Option<u32>) -> Result<Vec<ClipMeta>, ClipError> {
        let text = std::fs::read_to_string(path).map_err(io_err(path))?;
        let root: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| ClipError::format(path, format!("not valid JSON: {e}")))?;
        let meta_err = |msg: String| ClipError::Format { path: path.to_path_buf(), msg };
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
                let num = |key: &str| -> Result<f64, ClipError> {
                    clip.get(key)
                        .and_then(|v| v.as_f64())
                        .ok_or_else(|| meta_err(format!("{at} (clip {clip_uid}): missing number \"{key}\"")))
                };
                let frame = |key: &str| -> Result<u64, ClipError> {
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
    pub fn read(path: &Path, clip_uid: &str, video_fps: Option<u32>) -> Result<ClipMeta, ClipError> {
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
        Err(ClipError::Format {
            path: path.to_path_buf(),
            msg: format!("no clip with clip_uid {clip_uid:?} among its {} clips{close}", all.len()),
        })
    }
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
    fn metadata_errors_name_the_clip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("vq.json");
        let one_clip = |uid: &str, fps: f64| {
            let clip = format!(
                r#"{{"clip_uid":"{uid}","clip_fps":{fps:?},"video_start_frame":0,"video_end_frame":300,
                "video_start_sec":0,"video_end_sec":10}}"#
            );
            std::fs::write(&p, format!(r#"{{"videos":[{{"video_uid":"v","clips":[{clip}]}}]}}"#)).unwrap();
        };
        one_clip("abc", 7.0);
        let e = ClipMeta::read(&p, "abc", None).unwrap_err().to_string();
        assert!(e.contains("abc") && e.contains("not a multiple"), "{e}");
        std::fs::write(&p, r#"{"videos":[{"video_uid":"v","clips":[{"clip_uid":"abc","clip_fps":5.0}]}]}"#).unwrap();
        let e = ClipMeta::read(&p, "abc", None).unwrap_err().to_string();
        assert!(e.contains("video_start_frame") && e.contains("vq.json"), "{e}");
        one_clip("abcdef", 5.0);
        let e = ClipMeta::read(&p, "abcdeg", None).unwrap_err().to_string();
        assert!(e.contains("did you mean abcdef"), "{e}");
        assert_eq!(ClipMeta::read(&p, "abcdef", None).unwrap().video_fps, 30);
    }
}
