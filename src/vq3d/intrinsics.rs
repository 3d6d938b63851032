//! The camera that unprojects a box centre: a COLMAP camera (a model folder, `cameras.txt` /
//! `cameras.bin`, or a JSON `Camera`), or Ego4D's per-scan intrinsics
//! `{scan_uid: {"('W', 'H')": {f, cx, cy, k1, k2}}}` as a COLMAP `RADIAL_FISHEYE` camera
//! (`PINHOLE` when the entry says `"model": "PINHOLE"`, as our synthetic clips do). The per-scan
//! file is parsed by the same reader as `reconstruct --intrinsics`
//! ([`crate::ego4d::intrinsics::parse_scan_table`]).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;

use crate::colmap::camera_models::CameraModel;
use crate::colmap::model::Camera;
use crate::ego4d::intrinsics::{FisheyeIntrinsics, parse_scan_table, resolution_key};

/// Reading an input file failed.
pub type IntrinsicsError = crate::io_util::FileError;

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

/// Ego4D's `{f, cx, cy, k1, k2}` (with the entry's optional `model`) as a COLMAP camera of
/// size `w × h`.
pub fn ego4d_camera(e: &FisheyeIntrinsics, model: Option<&str>, w: u64, h: u64) -> Result<Camera, String> {
    let model = model.unwrap_or("RADIAL_FISHEYE");
    let (model, params) = match CameraModel::from_name(model) {
        Some(CameraModel::Pinhole) => (CameraModel::Pinhole, vec![e.f, e.f, e.cx, e.cy]),
        Some(CameraModel::SimplePinhole) => (CameraModel::SimplePinhole, vec![e.f, e.cx, e.cy]),
        Some(CameraModel::RadialFisheye) => (CameraModel::RadialFisheye, e.colmap_params().to_vec()),
        _ => return Err(format!("model '{model}': expected RADIAL_FISHEYE or PINHOLE")),
    };
    Ok(Camera { id: 1, model, width: w, height: h, params })
}

/// Reads a `cameras.txt` file (COLMAP's text layout) with the model's own text reader.
pub fn read_cameras_txt(path: &Path) -> Result<Vec<Camera>, IntrinsicsError> {
    let bytes = std::fs::read(path).map_err(|source| IntrinsicsError::Io { path: path.into(), source })?;
    let cams = crate::colmap::model::text::parse_cameras(&bytes).map_err(|e| fmt_err(path, e.to_string()))?;
    Ok(cams.into_values().collect())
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
        let scans = parse_scan_table(v)?;
        let mut out = BTreeMap::new();
        for (scan, res) in scans {
            let mut by_res = BTreeMap::new();
            for ((w, h), (intr, model)) in res {
                let cam = ego4d_camera(&intr, model.as_deref(), w as u64, h as u64)
                    .map_err(|m| format!("scan {scan:?} {}: {m}", resolution_key(w, h)))?;
                by_res.insert((w as u64, h as u64), cam);
            }
            out.insert(scan, by_res);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn per_scan_entries_through_the_shared_reader() {
        let v: Value = serde_json::from_str(
            r#"{"s": {"('320', '240')": {"f": 250, "cx": 160, "cy": 120, "k1": 0.0, "k2": 0.0, "model": "PINHOLE"},
                      "('640', '480')": {"f": "500.5", "cx": 320, "cy": 240, "k1": 0.1, "k2": -0.01}}}"#,
        )
        .unwrap();
        let i = Intrinsics::from_json(&v).unwrap();
        let c = i.camera(Some("s"), Some((320, 240))).unwrap();
        assert_eq!((c.model, c.params.clone()), (CameraModel::Pinhole, vec![250.0, 250.0, 160.0, 120.0]));
        let c = i.camera(None, Some((640, 480))).unwrap();
        assert_eq!((c.model, c.params.clone()), (CameraModel::RadialFisheye, vec![500.5, 320.0, 240.0, 0.1, -0.01]));
        let e = i.camera(Some("s"), None).unwrap_err();
        assert!(e.contains("several resolutions"), "{e}");
        let bad: Value = serde_json::from_str(r#"{"s": {"('3', '2')": {"f": 1, "cx": 1, "cy": 1, "k1": 0}}}"#).unwrap();
        let e = Intrinsics::from_json(&bad).unwrap_err();
        assert!(e.contains("\"k2\"") && e.contains("\"s\""), "{e}");
        let bad: Value = serde_json::from_str(
            r#"{"s": {"('3', '2')": {"f": 1, "cx": 1, "cy": 1, "k1": 0, "k2": 0, "model": "FOV"}}}"#,
        )
        .unwrap();
        assert!(Intrinsics::from_json(&bad).unwrap_err().contains("FOV"));
    }
}
