//! Ego4D's per-scan fisheye intrinsics: `scan_to_intrinsics.json`,
//! `{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}` — COLMAP's RADIAL_FISHEYE parameters for
//! frames of that resolution. Both Ego4D's file and the method authors' file use this layout;
//! `intrinsics` writes it too. Ego4D's own reader looks the resolution up from the first frame
//! (`str((str(W), str(H)))`), and so does [`ScanIntrinsicsFile::lookup`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io_util::{self, FileError};

#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsFileError {
    /// The file cannot be read, or is not the layout above.
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{path}: no scan {scan:?}; scans in the file: {available}")]
    NoScan { path: PathBuf, scan: String, available: String },
    #[error("{path}: cannot read the frame size: {msg}")]
    Frame { path: PathBuf, msg: String },
    #[error("{path}: scan {scan:?} has no intrinsics for {width}x{height}; it has: {available}")]
    NoResolution { path: PathBuf, scan: String, width: u32, height: u32, available: String },
}

/// RADIAL_FISHEYE parameters of one resolution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FisheyeIntrinsics {
    pub f: f64,
    pub cx: f64,
    pub cy: f64,
    pub k1: f64,
    pub k2: f64,
}

impl FisheyeIntrinsics {
    /// In COLMAP's RADIAL_FISHEYE order `f, cx, cy, k1, k2`.
    pub fn colmap_params(&self) -> [f64; 5] {
        [self.f, self.cx, self.cy, self.k1, self.k2]
    }

    /// `f,cx,cy,k1,k2` for `--ImageReader.camera_params`, each number printed so that it parses
    /// back to exactly the same f64.
    pub fn colmap_params_arg(&self) -> String {
        self.colmap_params().iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",")
    }
}

/// The COLMAP options that keep the given intrinsics fixed through the mapper's bundle
/// adjustments (`--Mapper.ba_refine_*` 0).
pub const FIXED_INTRINSICS_MAPPER_OPTIONS: [(&str, &str); 3] = [
    ("Mapper.ba_refine_focal_length", "0"),
    ("Mapper.ba_refine_principal_point", "0"),
    ("Mapper.ba_refine_extra_params", "0"),
];

/// The key Ego4D uses for a resolution: `('1920', '1080')`.
pub fn resolution_key(width: u32, height: u32) -> String {
    format!("('{width}', '{height}')")
}

/// Parses `('1920', '1080')` (quotes optional, also `1920x1080`).
pub fn parse_resolution_key(key: &str) -> Option<(u32, u32)> {
    let nums: Vec<&str> = key.split(|c: char| !c.is_ascii_digit()).filter(|s| !s.is_empty()).collect();
    let ok = key.chars().all(|c| c.is_ascii_digit() || " ()'\",x".contains(c));
    match (ok, nums.as_slice()) {
        (true, [w, h]) => Some((w.parse().ok()?, h.parse().ok()?)),
        _ => None,
    }
}

/// A whole `scan_to_intrinsics.json`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanIntrinsicsFile {
    /// scan → (width, height) → intrinsics.
    pub scans: BTreeMap<String, BTreeMap<(u32, u32), FisheyeIntrinsics>>,
    /// Where it was read from (for messages).
    pub path: PathBuf,
}

impl ScanIntrinsicsFile {
    pub fn read(path: &Path) -> Result<Self, IntrinsicsFileError> {
        let text = std::fs::read_to_string(path).map_err(FileError::io(path))?;
        let root: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| FileError::format(path, format!("not valid JSON: {e}")))?;
        let entries = parse_scan_table(&root).map_err(|msg| FileError::format(path, msg))?;
        // The layout is Ego4D's fisheye table; an entry that says it is another model (synth
        // writes `"model": "PINHOLE"` for pinhole clips) must not become a RADIAL_FISHEYE camera.
        let mut scans = BTreeMap::new();
        for (scan, res) in entries {
            let mut by_res = BTreeMap::new();
            for ((w, h), (intr, model)) in res {
                if let Some(m) = model.filter(|m| !m.eq_ignore_ascii_case("RADIAL_FISHEYE")) {
                    return Err(IntrinsicsFileError::File(FileError::Format {
                        path: path.to_path_buf(),
                        msg: format!(
                            "scan `{scan}`, resolution {w}x{h}: model {m}, but this file is read as RADIAL_FISHEYE \
                             intrinsics (f, cx, cy, k1, k2); for a {m} camera pass --camera-model and --camera-params"
                        ),
                    }));
                }
                by_res.insert((w, h), intr);
            }
            scans.insert(scan, by_res);
        }
        Ok(ScanIntrinsicsFile { scans, path: path.to_path_buf() })
    }

    /// Writes the Ego4D layout (atomically).
    pub fn write(&self, path: &Path) -> Result<(), IntrinsicsFileError> {
        Ok(io_util::write_json_atomic(path, &self.to_json()).map_err(FileError::io(path))?)
    }

    pub fn to_json(&self) -> serde_json::Value {
        let mut root = serde_json::Map::new();
        for (scan, res) in &self.scans {
            let mut m = serde_json::Map::new();
            for ((w, h), i) in res {
                m.insert(resolution_key(*w, *h), serde_json::to_value(i).expect("plain numbers"));
            }
            root.insert(scan.clone(), serde_json::Value::Object(m));
        }
        serde_json::Value::Object(root)
    }

    /// The intrinsics of `scan` at exactly `width`×`height` (errors list what there is).
    pub fn lookup(&self, scan: &str, width: u32, height: u32) -> Result<FisheyeIntrinsics, IntrinsicsFileError> {
        let res = self.scans.get(scan).ok_or_else(|| IntrinsicsFileError::NoScan {
            path: self.path.clone(),
            scan: scan.to_string(),
            available: self.scans.keys().map(|s| format!("{s:?}")).collect::<Vec<_>>().join(", "),
        })?;
        res.get(&(width, height)).copied().ok_or_else(|| IntrinsicsFileError::NoResolution {
            path: self.path.clone(),
            scan: scan.to_string(),
            width,
            height,
            available: res.keys().map(|(w, h)| format!("{w}x{h}")).collect::<Vec<_>>().join(", "),
        })
    }
}

/// One scan table parsed: scan → (width, height) → (intrinsics, the entry's optional `"model"`
/// name, which our synthetic clips write and Ego4D's files do not).
pub type ScanTable = BTreeMap<String, BTreeMap<(u32, u32), (FisheyeIntrinsics, Option<String>)>>;

/// The one parser of the `{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}` layout (used by
/// [`ScanIntrinsicsFile::read`] and by `localize`'s camera reader). Errors name the scan and key.
pub fn parse_scan_table(root: &serde_json::Value) -> Result<ScanTable, String> {
    let obj = root.as_object().ok_or("expected an object {scan_uid: {\"('W', 'H')\": {f, cx, cy, k1, k2}}}")?;
    let mut scans = BTreeMap::new();
    for (scan, res) in obj {
        let res = res.as_object().ok_or_else(|| format!("scan {scan:?}: expected an object of resolutions"))?;
        let mut by_res = BTreeMap::new();
        for (key, v) in res {
            let (w, h) = parse_resolution_key(key)
                .ok_or_else(|| format!("scan {scan:?}: resolution key {key:?} is not like \"('1920', '1080')\""))?;
            let num = |name: &str| -> Result<f64, String> {
                let x = v.get(name).ok_or_else(|| format!("scan {scan:?} {key}: missing \"{name}\""))?;
                // Ego4D's parser kept COLMAP's text, so numbers may come as strings.
                let n = x.as_f64().or_else(|| x.as_str().and_then(|s| s.trim().parse().ok()));
                n.filter(|n| n.is_finite())
                    .ok_or_else(|| format!("scan {scan:?} {key}: \"{name}\" = {x} is not a finite number"))
            };
            let intr =
                FisheyeIntrinsics { f: num("f")?, cx: num("cx")?, cy: num("cy")?, k1: num("k1")?, k2: num("k2")? };
            if intr.f <= 0.0 {
                return Err(format!("scan {scan:?} {key}: focal length {} must be > 0", intr.f));
            }
            let model = v.get("model").and_then(|m| m.as_str()).map(str::to_string);
            by_res.insert((w, h), (intr, model));
        }
        scans.insert(scan.clone(), by_res);
    }
    Ok(scans)
}

/// A fixed RADIAL_FISHEYE camera for COLMAP from a `scan_to_intrinsics.json` entry: what
/// `reconstruct --intrinsics FILE --scan UID` passes to the feature extractor and the mapper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FixedCamera {
    pub scan: String,
    pub width: u32,
    pub height: u32,
    pub intrinsics: FisheyeIntrinsics,
}

impl FixedCamera {
    /// `--ImageReader.*` options: one RADIAL_FISHEYE camera with exactly these parameters.
    pub fn feature_extractor_options(&self) -> Vec<(String, String)> {
        vec![
            ("ImageReader.camera_model".into(), "RADIAL_FISHEYE".into()),
            ("ImageReader.single_camera".into(), "1".into()),
            ("ImageReader.camera_params".into(), self.intrinsics.colmap_params_arg()),
        ]
    }

    /// `--Mapper.ba_refine_*` 0: the bundle adjustments keep the camera as given.
    pub fn mapper_options(&self) -> Vec<(String, String)> {
        FIXED_INTRINSICS_MAPPER_OPTIONS.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }
}

/// The fixed camera for the frames in `images_dir`: the resolution is read from the first frame
/// in name order (as Ego4D reads `color_0000000.jpg`), then looked up for `scan` in `file`.
pub fn fixed_camera_for_images(file: &Path, scan: &str, images_dir: &Path) -> Result<FixedCamera, IntrinsicsFileError> {
    let frame_err = |msg: String| IntrinsicsFileError::Frame { path: images_dir.to_path_buf(), msg };
    let mut names: Vec<PathBuf> = std::fs::read_dir(images_dir)
        .map_err(FileError::io(images_dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().is_some_and(|n| crate::poses::frame_map::is_image_name(&n.to_string_lossy())))
        .collect();
    names.sort();
    let first = names.first().ok_or_else(|| frame_err("no image files".into()))?;
    let (width, height) = image::image_dimensions(first).map_err(|e| frame_err(format!("{}: {e}", first.display())))?;
    let intrinsics = lookup(file, scan, width, height)?;
    Ok(FixedCamera { scan: scan.to_string(), width, height, intrinsics })
}

/// Reads `path` and looks up `scan` at `width`×`height`.
pub fn lookup(path: &Path, scan: &str, width: u32, height: u32) -> Result<FisheyeIntrinsics, IntrinsicsFileError> {
    ScanIntrinsicsFile::read(path)?.lookup(scan, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        assert_eq!(resolution_key(1920, 1080), "('1920', '1080')");
        assert_eq!(parse_resolution_key("('1920', '1080')"), Some((1920, 1080)));
        assert_eq!(parse_resolution_key("(1440, 1080)"), Some((1440, 1080)));
        assert_eq!(parse_resolution_key("1440x1080"), Some((1440, 1080)));
        assert_eq!(parse_resolution_key("('1920', '1080', '3')"), None);
        assert_eq!(parse_resolution_key("width"), None);
    }

    #[test]
    fn params_print_exactly() {
        let i = FisheyeIntrinsics { f: 1076.5858156306927, cx: 960.0, cy: 540.0, k1: 0.3148276404844933, k2: 0.1 };
        let back: Vec<f64> = i.colmap_params_arg().split(',').map(|s| s.parse().unwrap()).collect();
        assert_eq!(back, i.colmap_params());
    }

    #[test]
    fn bad_files_name_the_problem() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("s.json");
        std::fs::write(&p, r#"{"scan": {"('10', '20')": {"f": 1, "cx": 2, "cy": 3, "k1": 0.1}}}"#).unwrap();
        let e = ScanIntrinsicsFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("\"k2\"") && e.contains("s.json"), "{e}");
        std::fs::write(&p, r#"{"scan": {"10 by 20": {"f": 1, "cx": 2, "cy": 3, "k1": 0.1, "k2": 0}}}"#).unwrap();
        assert!(ScanIntrinsicsFile::read(&p).unwrap_err().to_string().contains("resolution key"));
        let pinhole =
            r#"{"synth": {"('320', '240')": {"f": 192, "cx": 160, "cy": 120, "k1": 0, "k2": 0, "model": "PINHOLE"}}}"#;
        std::fs::write(&p, pinhole).unwrap();
        let e = ScanIntrinsicsFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("synth") && e.contains("320x240") && e.contains("model PINHOLE"), "{e}");
        std::fs::write(&p, pinhole.replace("PINHOLE", "RADIAL_FISHEYE")).unwrap();
        assert_eq!(ScanIntrinsicsFile::read(&p).unwrap().scans["synth"][&(320, 240)].f, 192.0);
        std::fs::write(&p, r#"{"scan": {"('10', '20')": {"f": "5.5", "cx": 2, "cy": 3, "k1": 0.1, "k2": 0}}}"#)
            .unwrap();
        let f = ScanIntrinsicsFile::read(&p).unwrap();
        assert_eq!(f.lookup("scan", 10, 20).unwrap().f, 5.5);
        let e = f.lookup("scan", 11, 20).unwrap_err().to_string();
        assert!(e.contains("10x20") && e.contains("11x20"), "{e}");
        assert!(f.lookup("other", 10, 20).unwrap_err().to_string().contains("\"scan\""));
    }
}
