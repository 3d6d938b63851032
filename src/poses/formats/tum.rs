//! TUM trajectories: `timestamp tx ty tz qx qy qz qw` per line, `#` comments. The pose is
//! world_from_cam (the camera's position and orientation). A timestamp is a video frame index
//! when it is integral, or `round(t·fps)` when the frame rate is given; either way the record
//! keeps the timestamp's text as its name, so that two TUM files can be matched by it.

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::data_lines;
use crate::geometry::Rigid3;
use crate::poses::{PoseError, PoseRecord, fmt_err, io_err};

pub fn read(path: &Path, fps: Option<f64>) -> Result<Vec<PoseRecord>, PoseError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let mut out = Vec::new();
    for (line, _, parts) in data_lines(&text) {
        let bad = |why: &str| {
            fmt_err(path, format!("line {line}: {why}; expected a TUM line `timestamp tx ty tz qx qy qz qw`"))
        };
        if parts.len() != 8 {
            return Err(bad(&format!("{} fields", parts.len())));
        }
        let v: Vec<f64> =
            parts.iter().map(|p| p.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad("not a number"))?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad("not finite"));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if q.norm().is_nan() || q.norm() <= 1e-6 {
            return Err(bad("zero quaternion"));
        }
        let world_from_cam = Rigid3::new(UnitQuaternion::from_quaternion(q), Vector3::new(v[1], v[2], v[3]));
        let ts = v[0];
        let frame = match fps {
            Some(fps) => Some((ts * fps).round().max(0.0) as usize),
            None if ts >= 0.0 && ts.fract() == 0.0 => Some(ts as usize),
            None => None,
        };
        let cam_from_world = Some(world_from_cam.inverse());
        out.push(PoseRecord {
            frame,
            ..PoseRecord::named(parts[0], world_from_cam.translation, cam_from_world, "tum")
        });
    }
    if out.is_empty() {
        return Err(fmt_err(path, "no poses (TUM lines) in the file"));
    }
    Ok(out)
}
