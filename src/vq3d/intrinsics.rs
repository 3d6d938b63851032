//! The camera that unprojects a box centre: a COLMAP camera (a model folder, `cameras.txt` /
//! `cameras.bin`, or a JSON `Camera`), or Ego4D's per-scan intrinsics
//! `{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}` as a COLMAP `RADIAL_FISHEYE` camera
//! (`PINHOLE` when the entry says `"model": "PINHOLE"`, as our synthetic clips do).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::colmap::camera_models::CameraModel;
use crate::colmap::model::Camera;

#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
}

fn fmt_err(path: &Path, msg: impl Into<String>) -> IntrinsicsError {
    IntrinsicsError::Format { path: path.into(), msg: msg.into() }
}

/// Where cameras come from.
#[derive(Clone, Debug)]
pub enum Intrinsics {
    /// One camera for every clip.
    Single(Camera),
    /// Ego4D's per-scan table: scan → resolution `(W, H)` → camera.
    PerScan(BTreeMap<String, BTreeMap<(u64, u64), Camera>>),
}

/// Ego4D's `{f, cx, cy, k1, k2}` as a COLMAP camera of size `w × h`.
pub fn ego4d_camera(e: &Value, w: u64, h: u64) -> Result<Camera, String> {
    let n = |k: &str| e.get(k).and_then(Value::as_f64).ok_or_else(|| format!("'{k}': expected a number"));
    let (f, cx, cy) = (n("f")?, n("cx")?, n("cy")?);
    let model = e.get("model").and_then(Value::as_str).unwrap_or("RADIAL_FISHEYE");
    let (model, params) = match CameraModel::from_name(model) {
        Some(CameraModel::Pinhole) => (CameraModel::Pinhole, vec![f, f, cx, cy]),
        Some(CameraModel::SimplePinhole) => (CameraModel::SimplePinhole, vec![f, cx, cy]),
        Some(CameraModel::RadialFisheye) => (CameraModel::RadialFisheye, vec![f, cx, cy, n("k1")?, n("k2")?]),
        _ => return Err(format!("model '{model}': expected RADIAL_FISHEYE or PINHOLE")),
    };
    Ok(Camera { id: 1, model, width: w, height: h, params })
}

fn parse_resolution(key: &str) -> Option<(u64, u64)> {
    // "('1920', '1080')"
    let digits: Vec<u64> =
        key.split(|c: char| !c.is_ascii_digit()).filter(|s| !s.is_empty()).filter_map(|s| s.parse().ok()).collect();
    match digits.as_slice() {
        [w, h] => Some((*w, *h)),
        _ => None,
    }
}

/// Reads `cameras.txt` (COLMAP's text layout).
pub fn read_cameras_txt(path: &Path) -> Result<Vec<Camera>, IntrinsicsError> {
    let text = std::fs::read_to_string(path).map_err(|source| IntrinsicsError::Io { path: path.into(), source })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let t: Vec<&str> = line.split_whitespace().collect();
        let bad = || fmt_err(path, format!("line {}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]", i + 1));
        if t.len() < 4 {
            return Err(bad());
        }
        let model = CameraModel::from_name(t[1]).ok_or_else(bad)?;
        let params: Vec<f64> = t[4..].iter().map(|s| s.parse()).collect::<Result<_, _>>().map_err(|_| bad())?;
        if params.len() != model.num_params() {
            return Err(fmt_err(
                path,
                format!("line {}: {model} needs {} parameters, found {}", i + 1, model.num_params(), params.len()),
            ));
        }
        out.push(Camera {
            id: t[0].parse().map_err(|_| bad())?,
            model,
            width: t[2].parse().map_err(|_| bad())?,
            height: t[3].parse().map_err(|_| bad())?,
            params,
        });
    }
    Ok(out)
}

/// The cameras of a COLMAP model folder (binary or text).
fn model_cameras(dir: &Path) -> Result<Vec<Camera>, IntrinsicsError> {
    let rec = crate::colmap::model::read_model(dir).map_err(|e| fmt_err(dir, e.to_string()))?;
    Ok(rec.cameras.into_values().collect())
}

fn single(path: &Path, cams: Vec<Camera>) -> Result<Intrinsics, IntrinsicsError> {
    let mut it = cams.into_iter();
    match (it.next(), it.next()) {
        (Some(c), None) => Ok(Intrinsics::Single(c)),
        (None, _) => Err(fmt_err(path, "no camera")),
        (Some(_), Some(_)) => Err(fmt_err(path, "several cameras: localize needs one per clip (pass one camera)")),
    }
}

impl Intrinsics {
    /// Reads a model folder, `cameras.txt`/`.bin`, an Ego4D intrinsics JSON or a camera JSON.
    pub fn read(path: &Path) -> Result<Self, IntrinsicsError> {
        if path.is_dir() {
            return single(path, model_cameras(path)?);
        }
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with(".txt") {
            return single(path, read_cameras_txt(path)?);
        }
        if name.ends_with(".bin") {
            return single(path, model_cameras(path.parent().unwrap_or(Path::new(".")))?);
        }
        let text = std::fs::read_to_string(path).map_err(|source| IntrinsicsError::Io { path: path.into(), source })?;
        let v: Value = serde_json::from_str(&text).map_err(|e| fmt_err(path, format!("not JSON: {e}")))?;
        Self::from_json(&v).map_err(|m| fmt_err(path, m))
    }

    pub fn from_json(v: &Value) -> Result<Self, String> {
        if v.get("model").is_some() && v.get("params").is_some() {
            let c: Camera = serde_json::from_value(v.clone()).map_err(|e| format!("not a COLMAP camera: {e}"))?;
            if !c.params_valid() {
                return Err(format!("{} needs {} parameters, found {}", c.model, c.model.num_params(), c.params.len()));
            }
            return Ok(Intrinsics::Single(c));
        }
        let scans = v.as_object().ok_or("expected {scan_uid: {\"('W', 'H')\": {f, cx, cy, k1, k2}}}")?;
        let mut out = BTreeMap::new();
        for (scan, res) in scans {
            let res = res.as_object().ok_or_else(|| format!("{scan}: expected {{\"('W', 'H')\": {{...}}}}"))?;
            let mut by_res = BTreeMap::new();
            for (k, e) in res {
                let (w, h) =
                    parse_resolution(k).ok_or_else(|| format!("{scan}: resolution key {k:?} is not ('W', 'H')"))?;
                by_res.insert((w, h), ego4d_camera(e, w, h).map_err(|m| format!("{scan} {k}: {m}"))?);
            }
            out.insert(scan.clone(), by_res);
        }
        if out.is_empty() {
            return Err("no scan in the intrinsics file".into());
        }
        Ok(Intrinsics::PerScan(out))
    }

    /// The camera for a clip of scan `scan` (when known) and frame size `resolution` (when known).
    pub fn camera(&self, scan: Option<&str>, resolution: Option<(u64, u64)>) -> Result<&Camera, String> {
        let table = match self {
            Intrinsics::Single(c) => return Ok(c),
            Intrinsics::PerScan(t) => t,
        };
        let by_res = match scan {
            Some(s) => table
                .get(s)
                .ok_or_else(|| format!("no intrinsics for scan '{s}' (has: {:?})", table.keys().collect::<Vec<_>>()))?,
            None if table.len() == 1 => table.values().next().unwrap(),
            None => return Err("several scans in the intrinsics file and the clip names none (scan_uid)".into()),
        };
        match resolution {
            Some(r) => by_res.get(&r).ok_or_else(|| {
                format!("no intrinsics at {}×{} (has: {:?})", r.0, r.1, by_res.keys().collect::<Vec<_>>())
            }),
            None if by_res.len() == 1 => Ok(by_res.values().next().unwrap()),
            None => Err(format!("several resolutions {:?}: pass --resolution WxH", by_res.keys().collect::<Vec<_>>())),
        }
    }
}
