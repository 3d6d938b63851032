//! The frames a reconstruction uses. A video is cut by [`crate::pipeline::frames::extract`]
//! (Ego4D numbering, `WS/images/color_%07d.jpg`); a folder of images is used in place (every
//! `stride`-th image in frame-number order, listed for COLMAP in `WS/image_list.txt`). Either
//! way the map file name ↔ clip frame ↔ video frame is `WS/frames.json`
//! ([`crate::pipeline::frames::FrameMap`]).

use std::path::Path;

use crate::pipeline::frames::{FrameEntry, FrameMap, SourceKind, is_image_name};

use super::manifest::Fingerprint;

pub use crate::pipeline::frames::FRAMES_JSON;
pub const IMAGE_LIST: &str = "image_list.txt";

/// The frame map of an image folder used in place: frame numbers from the file names when
/// every name has one (else positions in name order), then every `stride`-th frame.
pub fn map_image_folder(dir: &Path, stride: usize) -> Result<FrameMap, String> {
    let mut map = match FrameMap::from_images_dir(dir, None) {
        Ok(m) => m,
        Err(numbered_err) => {
            let rd = std::fs::read_dir(dir).map_err(|e| format!("image folder {}: {e}", dir.display()))?;
            let mut names: Vec<String> = rd
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| is_image_name(n))
                .collect();
            names.sort();
            tracing::debug!("{numbered_err}; numbering images by their position in name order");
            let frames = names
                .into_iter()
                .enumerate()
                .map(|(i, file)| FrameEntry { file, clip_frame: i as u64, video_frame: None })
                .collect();
            FrameMap {
                version: 1,
                kind: SourceKind::Images,
                source: dir.to_path_buf(),
                images_dir: dir.to_path_buf(),
                pattern: String::new(),
                clip: None,
                stride: 1,
                width: None,
                height: None,
                missing_at_end: 0,
                frames,
            }
        }
    };
    if map.frames.is_empty() {
        return Err(format!("image folder {} has no images (.jpg, .jpeg, .png, .bmp, .tif, .tiff)", dir.display()));
    }
    let stride = stride.max(1);
    if stride > 1 {
        map.frames = map.frames.into_iter().step_by(stride).collect();
        map.stride = stride as u64;
    }
    Ok(map)
}

/// Adds the identity of every listed image (name, size, modification time) to `fp`.
pub fn fingerprint_images(map: &FrameMap, fp: &mut Fingerprint) -> Result<(), String> {
    fp.field(&map.images_dir.display().to_string());
    for f in &map.frames {
        let p = map.images_dir.join(&f.file);
        let md = std::fs::metadata(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        fp.field(&f.file).field(&md.len().to_string()).field(&mtime_ns(&md).to_string());
    }
    Ok(())
}

/// Modification time in nanoseconds since the epoch (0 when unknown).
pub fn mtime_ns(md: &std::fs::Metadata) -> u128 {
    md.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos())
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
        let files: Vec<_> = m.frames.iter().map(|f| (f.file.as_str(), f.clip_frame)).collect();
        assert_eq!(files, [("frame_000002.jpg", 2), ("frame_000010.jpg", 10)]);
        assert_eq!(m.stride, 2);
        let e = map_image_folder(&d.path().join("missing"), 1).unwrap_err();
        assert!(e.contains("missing"), "{e}");
        let empty = tempfile::tempdir().unwrap();
        assert!(map_image_folder(empty.path(), 1).unwrap_err().contains("has no images"));
        let plain = tempfile::tempdir().unwrap();
        for n in ["b.jpg", "a.jpg"] {
            std::fs::write(plain.path().join(n), b"x").unwrap();
        }
        let m = map_image_folder(plain.path(), 1).unwrap();
        assert_eq!(
            m.frames.iter().map(|f| (f.file.as_str(), f.clip_frame)).collect::<Vec<_>>(),
            [("a.jpg", 0), ("b.jpg", 1)]
        );
    }
}
