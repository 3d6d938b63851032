//! Which video frame each model image stands for: the frame map `reconstruct` writes
//! (`WS/frames.json`), else the digits in the image name (`frame_000123.jpg` → 123).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::poses::frame_index_from_name;

#[derive(Debug, thiserror::Error)]
pub enum FrameMapError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

/// Image name → video frame index.
#[derive(Clone, Debug, Default)]
pub struct FrameMap {
    by_name: HashMap<String, usize>,
}

const NAME_KEYS: [&str; 6] = ["name", "image", "image_name", "file", "file_name", "filename"];
/// The index the pose tables use comes first: Ego4D's pose files are indexed like the extracted
/// frames (`color_%07d.jpg`), which `frames.json` calls `clip_frame`.
const FRAME_KEYS: [&str; 6] = ["clip_frame", "video_frame", "video_frame_index", "frame_index", "frame", "fno"];

fn basename(name: &str) -> &str {
    name.rsplit(['/', '\\']).next().unwrap_or(name)
}

impl FrameMap {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn insert(&mut self, name: &str, frame: usize) {
        self.by_name.insert(name.to_string(), frame);
    }

    pub fn len(&self) -> usize {
        self.by_name.len()
    }

    pub fn is_empty(&self) -> bool {
        self.by_name.is_empty()
    }

    /// The video frame of `name`: from the map (full name or file name), else from its digits.
    pub fn frame_of(&self, name: &str) -> Option<usize> {
        if !self.by_name.is_empty()
            && let Some(f) = self.by_name.get(name).or_else(|| self.by_name.get(basename(name)))
        {
            return Some(*f);
        }
        frame_index_from_name(name)
    }

    /// Reads a frame map: a JSON array of records (or such an array under `frames`/`images`),
    /// each with an image name (`name`, `image`, `file`, …) and a video frame index
    /// (`video_frame`, `frame_index`, `frame`, …); or an object `{name: frame}`.
    pub fn read(path: &Path) -> Result<Self, FrameMapError> {
        let fmt = |msg: String| FrameMapError::Format { path: path.to_path_buf(), msg };
        let text =
            std::fs::read_to_string(path).map_err(|source| FrameMapError::Io { path: path.to_path_buf(), source })?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| fmt(format!("not JSON: {e}")))?;
        let mut map = FrameMap::new();
        let records = match &v {
            serde_json::Value::Array(a) => Some(a),
            serde_json::Value::Object(o) => {
                ["frames", "images"].iter().find_map(|k| o.get(*k).and_then(|x| x.as_array()))
            }
            _ => None,
        };
        if let Some(records) = records {
            for (i, r) in records.iter().enumerate() {
                let name = NAME_KEYS.iter().find_map(|k| r.get(*k).and_then(|x| x.as_str()));
                let frame = FRAME_KEYS.iter().find_map(|k| r.get(*k).and_then(|x| x.as_u64()));
                match (name, frame) {
                    (Some(n), Some(f)) => map.insert(n, f as usize),
                    _ => {
                        return Err(fmt(format!(
                            "record {i}: expected an image name ({}) and a video frame index ({})",
                            NAME_KEYS.join("/"),
                            FRAME_KEYS.join("/")
                        )));
                    }
                }
            }
        } else if let serde_json::Value::Object(o) = &v {
            for (k, x) in o {
                let f = x
                    .as_u64()
                    .ok_or_else(|| fmt(format!("'{k}': expected a video frame index (or a list of frame records)")))?;
                map.insert(k, f as usize);
            }
        } else {
            return Err(fmt("expected a list of {name, video_frame} records or an object {name: frame}".into()));
        }
        if map.is_empty() {
            return Err(fmt("no frames in the frame map".into()));
        }
        Ok(map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_records_and_objects() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("frames.json");
        std::fs::write(&p, r#"{"frames": [{"name": "000001.jpg", "video_frame": 40}, {"name": "b.jpg", "video_frame": 9, "clip_frame": 2}]}"#).unwrap();
        let m = FrameMap::read(&p).unwrap();
        assert_eq!(m.frame_of("000001.jpg"), Some(40));
        assert_eq!(m.frame_of("images/000001.jpg"), Some(40));
        assert_eq!(m.frame_of("frame_000007.jpg"), Some(7));
        assert_eq!(m.frame_of("b.jpg"), Some(2));
        // The layout `vq3d-colmap frames` writes.
        std::fs::write(
            &p,
            r#"{"version": 1, "frames": [{"file": "color_0000005.jpg", "clip_frame": 5, "video_frame": null}]}"#,
        )
        .unwrap();
        assert_eq!(FrameMap::read(&p).unwrap().frame_of("color_0000005.jpg"), Some(5));
        std::fs::write(&p, r#"{"a.jpg": 3}"#).unwrap();
        assert_eq!(FrameMap::read(&p).unwrap().frame_of("a.jpg"), Some(3));
        std::fs::write(&p, r#"[{"name": "a.jpg"}]"#).unwrap();
        let e = FrameMap::read(&p).unwrap_err().to_string();
        assert!(e.contains("record 0"), "{e}");
    }
}
