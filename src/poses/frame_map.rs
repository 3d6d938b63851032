//! Which video frame each image stands for. Our `frames.json` ([`FrameMap`]: file name ↔ clip
//! frame ↔ video frame, written by `frames` and `reconstruct`), other producers' frame lists
//! ([`FrameIndex`]: any JSON list of `{name, frame}` records, or `{name: frame}`), and, for
//! images without a map, the digits in the name ([`frame_index_from_name`]). One reader reads
//! both, in a mode: strict (ours only, every field) or lenient (ours or another layout).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::ego4d::clip::ClipMeta;
use crate::io_util;

/// The file name of the frame map inside a workspace or output folder.
pub const FRAMES_JSON: &str = "frames.json";

/// Reading a frame map (or listing an image folder) failed.
pub type FrameMapError = crate::io_util::FileError;

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> FrameMapError + '_ {
    FrameMapError::io(path)
}

/// The video frame index a file name stands for: the last run of digits in its stem
/// (`frame_000123.jpg` → 123, Ego4D's `color_0000861.jpg` → 861). `None` without digits.
pub fn frame_index_from_name(name: &str) -> Option<usize> {
    let file = basename(name);
    let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end].rfind(|c: char| !c.is_ascii_digit()).map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

fn basename(name: &str) -> &str {
    name.rsplit(['/', '\\']).next().unwrap_or(name)
}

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
    /// Reads our `frames.json` (strictly: every field, no file listed twice).
    pub fn read(path: &Path) -> Result<FrameMap, FrameMapError> {
        match read_frame_map(path, FrameMapMode::Strict)? {
            Parsed::Ours(m) => Ok(m),
            Parsed::Index(_) => unreachable!("strict mode reads only our layout"),
        }
    }

    pub fn write(&self, path: &Path) -> Result<(), FrameMapError> {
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
    pub fn from_images_dir(dir: &Path, clip: Option<&ClipMeta>) -> Result<FrameMap, FrameMapError> {
        let mut frames = Vec::new();
        for e in std::fs::read_dir(dir).map_err(io_err(dir))? {
            let e = e.map_err(io_err(dir))?;
            let name = e.file_name().to_string_lossy().into_owned();
            if !is_image_name(&name) {
                continue;
            }
            let Some(idx) = frame_index_from_name(&name) else {
                return Err(FrameMapError::Format {
                    path: dir.to_path_buf(),
                    msg: format!("image {name} has no frame number in its name"),
                });
            };
            let idx = idx as u64;
            frames.push(FrameEntry { file: name, clip_frame: idx, video_frame: clip.map(|c| c.video_frame(idx)) });
        }
        frames.sort_by(|a, b| (a.clip_frame, &a.file).cmp(&(b.clip_frame, &b.file)));
        if let Some(w) = frames.windows(2).find(|w| w[0].clip_frame == w[1].clip_frame) {
            return Err(FrameMapError::Format {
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

/// How strictly [`read_frame_map`] reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameMapMode {
    /// Our `frames.json` only, every field present, no file listed twice.
    Strict,
    /// Ours (strictly, when the file says it is ours by `version` and `kind`), or any list of
    /// records with an image name and a frame index, or an object `{name: frame}`.
    Lenient,
}

/// What [`read_frame_map`] found.
pub enum Parsed {
    Ours(FrameMap),
    Index(FrameIndex),
}

const NAME_KEYS: [&str; 6] = ["name", "image", "image_name", "file", "file_name", "filename"];
/// The index the pose tables use comes first: Ego4D's pose files are indexed like the extracted
/// frames (`color_%07d.jpg`), which `frames.json` calls `clip_frame`.
const FRAME_KEYS: [&str; 6] = ["clip_frame", "video_frame", "video_frame_index", "frame_index", "frame", "fno"];

/// Reads a frame map file in `mode`.
pub fn read_frame_map(path: &Path, mode: FrameMapMode) -> Result<Parsed, FrameMapError> {
    let fmt = |msg: String| FrameMapError::Format { path: path.to_path_buf(), msg };
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| fmt(format!("not valid JSON: {e}")))?;
    let ours = v.get("version").is_some() && v.get("kind").is_some();
    if mode == FrameMapMode::Strict || ours {
        let map: FrameMap = serde_json::from_value(v).map_err(|e| fmt(format!("not a frames.json frame map: {e}")))?;
        let mut seen = std::collections::HashSet::new();
        if let Some(f) = map.frames.iter().find(|f| !seen.insert(f.file.as_str())) {
            return Err(fmt(format!("file {} listed twice", f.file)));
        }
        return Ok(Parsed::Ours(map));
    }
    let mut index = FrameIndex::new();
    let records = match &v {
        Value::Array(a) => Some(a),
        Value::Object(o) => ["frames", "images"].iter().find_map(|k| o.get(*k).and_then(|x| x.as_array())),
        _ => None,
    };
    if let Some(records) = records {
        for (i, r) in records.iter().enumerate() {
            let name = NAME_KEYS.iter().find_map(|k| r.get(*k).and_then(|x| x.as_str()));
            let frame = FRAME_KEYS.iter().find_map(|k| r.get(*k).and_then(|x| x.as_u64()));
            match (name, frame) {
                (Some(n), Some(f)) => index.insert(n, f as usize),
                _ => {
                    return Err(fmt(format!(
                        "record {i}: expected an image name ({}) and a video frame index ({})",
                        NAME_KEYS.join("/"),
                        FRAME_KEYS.join("/")
                    )));
                }
            }
        }
    } else if let Value::Object(o) = &v {
        for (k, x) in o {
            let f = x
                .as_u64()
                .ok_or_else(|| fmt(format!("'{k}': expected a video frame index (or a list of frame records)")))?;
            index.insert(k, f as usize);
        }
    } else {
        return Err(fmt("expected a list of {name, video_frame} records or an object {name: frame}".into()));
    }
    Ok(Parsed::Index(index))
}

/// Image name → video frame index, for images named by another producer.
#[derive(Clone, Debug, Default)]
pub struct FrameIndex {
    by_name: HashMap<String, usize>,
}

impl FrameIndex {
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

    /// Reads any frame map leniently (see [`FrameMapMode::Lenient`]); ours maps each file to
    /// its clip frame (the index pose tables use).
    pub fn read(path: &Path) -> Result<Self, FrameMapError> {
        let index = match read_frame_map(path, FrameMapMode::Lenient)? {
            Parsed::Ours(m) => Self::from(&m),
            Parsed::Index(i) => i,
        };
        if index.is_empty() {
            return Err(FrameMapError::Format { path: path.to_path_buf(), msg: "no frames in the frame map".into() });
        }
        Ok(index)
    }
}

impl From<&FrameMap> for FrameIndex {
    fn from(m: &FrameMap) -> Self {
        let mut index = FrameIndex::new();
        for f in &m.frames {
            index.insert(&f.file, f.clip_frame as usize);
        }
        index
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_index_from_names() {
        use super::frame_index_from_name as f;
        assert_eq!(f("frame_000123.jpg"), Some(123));
        assert_eq!(f("images/color_0000861.jpg"), Some(861));
        assert_eq!(f("7.png"), Some(7));
        assert_eq!(f("abc.jpg"), None);
    }

    #[test]
    fn reads_records_and_objects() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("frames.json");
        std::fs::write(&p, r#"{"frames": [{"name": "000001.jpg", "video_frame": 40}, {"name": "b.jpg", "video_frame": 9, "clip_frame": 2}]}"#).unwrap();
        let m = FrameIndex::read(&p).unwrap();
        assert_eq!(m.frame_of("000001.jpg"), Some(40));
        assert_eq!(m.frame_of("images/000001.jpg"), Some(40));
        assert_eq!(m.frame_of("frame_000007.jpg"), Some(7));
        assert_eq!(m.frame_of("b.jpg"), Some(2));
        // The layout `vq3d-colmap frames` writes, read strictly in either mode.
        let ours = r#"{"version": 1, "kind": "images", "source": "i", "images_dir": "i", "pattern": "",
            "stride": 1, "frames": [{"file": "color_0000005.jpg", "clip_frame": 5, "video_frame": null}]}"#;
        std::fs::write(&p, ours).unwrap();
        assert_eq!(FrameIndex::read(&p).unwrap().frame_of("color_0000005.jpg"), Some(5));
        assert_eq!(FrameMap::read(&p).unwrap().frames[0].clip_frame, 5);
        std::fs::write(&p, ours.replace(r#"}]}"#, r#"}, {"file": "color_0000005.jpg", "clip_frame": 6}]}"#)).unwrap();
        for e in [FrameIndex::read(&p).unwrap_err().to_string(), FrameMap::read(&p).unwrap_err().to_string()] {
            assert!(e.contains("listed twice"), "{e}");
        }
        std::fs::write(&p, r#"{"a.jpg": 3}"#).unwrap();
        assert_eq!(FrameIndex::read(&p).unwrap().frame_of("a.jpg"), Some(3));
        let e = FrameMap::read(&p).unwrap_err().to_string();
        assert!(e.contains("not a frames.json frame map"), "{e}");
        std::fs::write(&p, r#"[{"name": "a.jpg"}]"#).unwrap();
        let e = FrameIndex::read(&p).unwrap_err().to_string();
        assert!(e.contains("record 0"), "{e}");
    }
}
