//! What a COLMAP stage produced, checked before the next stage starts. COLMAP 3.8 exits 0 when
//! it could read none of the images, and the next stage then aborts with a glog stack trace
//! (`Check failed: max_num_elems > 0`); these checks turn that into one line that names the
//! files and COLMAP's reason for each.

use std::path::Path;

use rusqlite::OpenFlags;

/// A file COLMAP's feature extractor did not take, with the reason its log gives.
#[derive(Clone, Debug, PartialEq)]
pub struct Refused {
    pub name: String,
    pub reason: String,
}

/// `Name: X` followed by `ERROR: why` in `feature_extractor`'s output.
pub fn refused_files(log_text: &str) -> Vec<Refused> {
    let mut out = Vec::new();
    let mut current: Option<&str> = None;
    for line in log_text.lines() {
        let t = line.trim();
        if let Some(n) = t.strip_prefix("Name:") {
            current = Some(n.trim());
        } else if let (Some(reason), Some(name)) = (t.strip_prefix("ERROR:"), current) {
            out.push(Refused { name: name.to_string(), reason: reason.trim().trim_end_matches('.').to_string() });
            current = None;
        } else if t.starts_with("Processed file") {
            current = None;
        }
    }
    out
}

fn list(refused: &[Refused]) -> String {
    let mut s: Vec<String> = refused.iter().take(5).map(|r| format!("{}: {}", r.name, r.reason)).collect();
    if refused.len() > 5 {
        s.push(format!("and {} more", refused.len() - 5));
    }
    s.join("; ")
}

fn count(db: &Path, sql: &str) -> Result<u64, String> {
    let c = rusqlite::Connection::open_with_flags(db, OpenFlags::SQLITE_OPEN_READ_ONLY)
        .map_err(|e| format!("{}: {e}", db.display()))?;
    c.query_row(sql, [], |r| r.get::<_, i64>(0)).map(|n| n.max(0) as u64).map_err(|e| format!("{}: {e}", db.display()))
}

/// After feature extraction: every frame in the database, and at least two with features. A
/// frame refused for its size under one shared camera is an error (the option contradicts the
/// input); other unreadable frames are returned as warnings when at least two frames remain.
pub fn after_features(db: &Path, num_frames: usize, log: &Path) -> Result<Vec<String>, String> {
    let images = count(db, "SELECT COUNT(*) FROM images")?;
    let with_features = count(db, "SELECT COUNT(*) FROM keypoints WHERE rows > 0")?;
    let refused = refused_files(&std::fs::read_to_string(log).unwrap_or_default());
    let sizes: Vec<Refused> = refused.iter().filter(|r| r.reason.contains("different dimensions")).cloned().collect();
    if !sizes.is_empty() {
        return Err(format!(
            "{} of {num_frames} frames have another size than the first, and one camera is shared by all frames: {} (give frames of one size, or drop --camera-model / single_camera)",
            sizes.len(),
            list(&sizes)
        ));
    }
    if images < 2 || with_features < 2 {
        let why = if refused.is_empty() { String::new() } else { format!(": {}", list(&refused)) };
        return Err(format!(
            "{images} of {num_frames} images could be read and {with_features} have features (at least 2 are needed){why}; log {}",
            log.display()
        ));
    }
    let mut warnings = Vec::new();
    if (images as usize) < num_frames {
        warnings.push(format!(
            "{} of {num_frames} frames could not be read and stay without a pose: {}",
            num_frames - images as usize,
            if refused.is_empty() { format!("see {}", log.display()) } else { list(&refused) }
        ));
    }
    Ok(warnings)
}

/// After matching: at least one verified pair, or the mapper has nothing to start from.
pub fn after_matching(db: &Path) -> Result<(), String> {
    let verified = count(db, "SELECT COUNT(*) FROM two_view_geometries WHERE rows > 0")?;
    if verified == 0 {
        let images = count(db, "SELECT COUNT(*) FROM images")?;
        return Err(format!(
            "no verified image pair among {images} images: no two frames share enough matching features (too little texture or overlap, or too few SIFT features)"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refused_files_come_from_the_extractor_log() {
        let log = "Processed file [1/3]\n  Name:            frame_000001.jpg\n  ERROR: Failed to read image file format.\nProcessed file [2/3]\n  Name:            frame_000002.jpg\n  Dimensions:      320 x 240\n  Features:        812\nProcessed file [3/3]\n  Name: b.jpg\n  ERROR: Single camera specified, but images have different dimensions.\n";
        let r = refused_files(log);
        assert_eq!(r.len(), 2);
        assert_eq!(
            r[0],
            Refused { name: "frame_000001.jpg".into(), reason: "Failed to read image file format".into() }
        );
        assert!(r[1].reason.contains("different dimensions"));
    }
}
