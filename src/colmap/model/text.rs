//! COLMAP's text model layout (`cameras.txt`, `images.txt`, `points3D.txt`), written exactly as
//! COLMAP 3.8's `model_converter --output_type TXT` writes it: the same header comments, numbers
//! printed like C++ streams with `precision(17)` (`%.17g`), `-1` for "no 3D point", and the
//! same trailing-space quirks. COLMAP ≥ 3.12's `rigs.txt` and `frames.txt` are read and written
//! as that version's `Reconstruction::WriteText` does; its `images.txt` differs from 3.8's only
//! in a trailing space after each non-empty line of 2D points and in keeping quaternions as
//! stored (see [`super::ModelLayout`]).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::io::{BufRead, Write};
use std::path::Path;

use nalgebra::{Vector2, Vector3};

use super::binary::MapBuilder;
use super::{
    Camera, DataId, Frame, INVALID_POINT3D_ID, Image, ModelError, ModelLayout, Point2D, Point3D, Rig, SensorId,
    SensorType, TrackElement, pose_to_qvec, qvec_to_pose,
};
use crate::colmap::camera_models::CameraModel;

/// Appends `v` formatted as C's `%.17g` (what `std::ostream` prints with `precision(17)`).
pub fn push_g17(out: &mut String, v: f64) {
    const P: i32 = 17;
    if v.is_nan() {
        out.push_str(if v.is_sign_negative() { "-nan" } else { "nan" });
        return;
    }
    if v.is_infinite() {
        out.push_str(if v < 0.0 { "-inf" } else { "inf" });
        return;
    }
    let mut e = String::with_capacity(32);
    write!(e, "{:.*e}", (P - 1) as usize, v).unwrap();
    let epos = e.rfind('e').unwrap();
    let x: i32 = e[epos + 1..].parse().unwrap();
    if !(-4..P).contains(&x) {
        let mant = strip_zeros(&e[..epos]);
        out.push_str(mant);
        out.push('e');
        out.push(if x < 0 { '-' } else { '+' });
        let _ = write!(out, "{:02}", x.abs());
    } else {
        let mut f = String::with_capacity(32);
        write!(f, "{:.*}", (P - 1 - x) as usize, v).unwrap();
        out.push_str(strip_zeros(&f));
    }
}

fn strip_zeros(s: &str) -> &str {
    if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.') } else { s }
}

/// `%.17g` as a new string.
pub fn g17(v: f64) -> String {
    let mut s = String::new();
    push_g17(&mut s, v);
    s
}

struct Lines<'a, R> {
    r: R,
    path: &'a Path,
    line: String,
    number: u64,
}

impl<'a, R: BufRead> Lines<'a, R> {
    /// Reads the next raw line (without its end); `false` at the end of the file.
    fn next_raw(&mut self) -> Result<bool, ModelError> {
        self.line.clear();
        let mut bytes = Vec::new();
        let n = self.r.read_until(b'\n', &mut bytes).map_err(|e| ModelError::io(self.path, e))?;
        if n == 0 {
            return Ok(false);
        }
        self.number += 1;
        match String::from_utf8(bytes) {
            Ok(s) => self.line = s,
            Err(_) => return Err(self.err("-", "line is not valid UTF-8".into())),
        }
        let trimmed = self.line.trim_end_matches(['\n', '\r']).len();
        self.line.truncate(trimmed);
        Ok(true)
    }

    /// The next line that is neither empty nor a `#` comment.
    fn next_data(&mut self) -> Result<bool, ModelError> {
        loop {
            if !self.next_raw()? {
                return Ok(false);
            }
            let t = self.line.trim();
            if !t.is_empty() && !t.starts_with('#') {
                return Ok(true);
            }
        }
    }

    fn err(&self, record: &str, message: String) -> ModelError {
        ModelError::Invalid {
            path: self.path.to_path_buf(),
            location: format!("line {}", self.number),
            record: record.to_string(),
            message,
        }
    }
}

fn parse<T: std::str::FromStr>(tok: Option<&str>, what: &str) -> Result<T, String> {
    let tok = tok.ok_or_else(|| format!("line ends before {what}"))?;
    tok.parse::<T>().map_err(|_| format!("expected {what}, found {tok:?}"))
}

fn parse_f64(tok: Option<&str>, what: &str) -> Result<f64, String> {
    let v: f64 = parse(tok, what)?;
    if v.is_finite() { Ok(v) } else { Err(format!("{what} must be a finite number, found {v}")) }
}

pub(crate) fn read_cameras<R: BufRead>(
    r: R,
    path: &Path,
    mut order: Option<&mut Vec<u32>>,
) -> Result<BTreeMap<u32, Camera>, ModelError> {
    let mut lines = Lines { r, path, line: String::new(), number: 0 };
    let mut cameras = BTreeMap::new();
    let mut index = 0u64;
    while lines.next_data()? {
        let rec = format!("camera #{index}");
        let cam = (|| {
            let mut t = lines.line.split_ascii_whitespace();
            let id: u32 = parse(t.next(), "camera id (integer)")?;
            let name = t.next().ok_or("line ends before the camera model name")?;
            let model = CameraModel::from_name(name).ok_or_else(|| format!("unknown camera model {name:?}"))?;
            let width: u64 = parse(t.next(), "width (integer)")?;
            let height: u64 = parse(t.next(), "height (integer)")?;
            let params = (0..model.num_params())
                .map(|k| parse_f64(t.next(), &format!("{model} parameter {} of {}", k + 1, model.num_params())))
                .collect::<Result<Vec<_>, _>>()?;
            if t.next().is_some() {
                return Err(format!("more than the {} parameters of {model}", model.num_params()));
            }
            Ok(Camera { id, model, width, height, params })
        })()
        .map_err(|m: String| lines.err(&rec, m))?;
        let id = cam.id;
        if cameras.insert(id, cam).is_some() {
            return Err(lines.err(&rec, format!("duplicate camera id {id}")));
        }
        if let Some(o) = order.as_deref_mut() {
            o.push(id);
        }
        index += 1;
    }
    Ok(cameras)
}

pub(crate) fn read_images<R: BufRead>(
    r: R,
    path: &Path,
    layout: ModelLayout,
    mut order: Option<&mut Vec<u32>>,
) -> Result<BTreeMap<u32, Image>, ModelError> {
    let mut lines = Lines { r, path, line: String::new(), number: 0 };
    let mut images = BTreeMap::new();
    let mut index = 0u64;
    while lines.next_data()? {
        let rec = format!("image #{index}");
        let head = (|| {
            let mut t = lines.line.split_ascii_whitespace();
            let id: u32 = parse(t.next(), "image id (integer)")?;
            let mut q = [0.0; 4];
            for (k, n) in ["QW", "QX", "QY", "QZ"].iter().enumerate() {
                q[k] = parse_f64(t.next(), n)?;
            }
            let mut tr = [0.0; 3];
            for (k, n) in ["TX", "TY", "TZ"].iter().enumerate() {
                tr[k] = parse_f64(t.next(), n)?;
            }
            let camera_id: u32 = parse(t.next(), "camera id (integer)")?;
            let name = t.next().ok_or("line ends before the image name")?.to_string();
            if t.next().is_some() {
                return Err("more than 10 fields (an image name cannot contain spaces in images.txt)".to_string());
            }
            let rigid = qvec_to_pose(q, tr, layout)?;
            Ok((id, rigid, camera_id, name))
        })()
        .map_err(|m: String| lines.err(&rec, m))?;
        let (id, cam_from_world, camera_id, name) = head;
        let rec = format!("image #{index} (id {id})");
        if !lines.next_raw()? {
            return Err(lines.err(&rec, "file ends before the line of 2D points".into()));
        }
        let points2d = (|| {
            let toks: Vec<&str> = lines.line.split_ascii_whitespace().collect();
            if !toks.len().is_multiple_of(3) {
                return Err(format!("2D points need 3 fields each (X Y POINT3D_ID), found {} fields", toks.len()));
            }
            toks.chunks_exact(3)
                .enumerate()
                .map(|(k, c)| {
                    let x = parse_f64(Some(c[0]), &format!("X of 2D point {k}"))?;
                    let y = parse_f64(Some(c[1]), &format!("Y of 2D point {k}"))?;
                    let pid: i64 = match c[2].parse::<i64>() {
                        Ok(v) => v,
                        Err(_) => match c[2].parse::<u64>() {
                            Ok(v) if v == u64::MAX => -1,
                            _ => return Err(format!("expected POINT3D_ID of 2D point {k}, found {:?}", c[2])),
                        },
                    };
                    let point3d_id = match pid {
                        -1 => INVALID_POINT3D_ID,
                        v if v >= 0 => v as u64,
                        v => return Err(format!("POINT3D_ID of 2D point {k} is {v} (expected ≥ 0 or -1)")),
                    };
                    Ok(Point2D { xy: Vector2::new(x, y), point3d_id })
                })
                .collect::<Result<Vec<_>, _>>()
        })()
        .map_err(|m: String| lines.err(&rec, m))?;
        if images.insert(id, Image { id, cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(lines.err(&rec, format!("duplicate image id {id}")));
        }
        if let Some(o) = order.as_deref_mut() {
            o.push(id);
        }
        index += 1;
    }
    Ok(images)
}

pub(crate) fn read_points3d<R: BufRead>(
    r: R,
    path: &Path,
    mut order: Option<&mut Vec<u64>>,
) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    let mut lines = Lines { r, path, line: String::new(), number: 0 };
    let mut points = MapBuilder::new(0);
    let mut index = 0u64;
    while lines.next_data()? {
        let p = (|| {
            let mut t = lines.line.split_ascii_whitespace();
            let id: u64 = parse(t.next(), "point3D id (integer)")?;
            let x = parse_f64(t.next(), "X")?;
            let y = parse_f64(t.next(), "Y")?;
            let z = parse_f64(t.next(), "Z")?;
            let r: u8 = parse(t.next(), "R (0-255)")?;
            let g: u8 = parse(t.next(), "G (0-255)")?;
            let b: u8 = parse(t.next(), "B (0-255)")?;
            let error = parse_f64(t.next(), "ERROR")?;
            let rest: Vec<&str> = t.collect();
            if !rest.len().is_multiple_of(2) {
                return Err(format!("track needs 2 fields per element (IMAGE_ID POINT2D_IDX), found {}", rest.len()));
            }
            let track = rest
                .chunks_exact(2)
                .enumerate()
                .map(|(k, c)| {
                    Ok(TrackElement {
                        image_id: parse(Some(c[0]), &format!("IMAGE_ID of track element {k}"))?,
                        point2d_idx: parse(Some(c[1]), &format!("POINT2D_IDX of track element {k}"))?,
                    })
                })
                .collect::<Result<Vec<_>, String>>()?;
            Ok(Point3D { id, xyz: Vector3::new(x, y, z), rgb: [r, g, b], error, track })
        })()
        .map_err(|m: String| lines.err(&format!("point3D #{index}"), m))?;
        if let Some(o) = order.as_deref_mut() {
            o.push(p.id);
        }
        points.push(p.id, p);
        index += 1;
    }
    points.finish().map_err(|map| ModelError::Invalid {
        path: path.to_path_buf(),
        location: "whole file".into(),
        record: "points3D".into(),
        message: format!("duplicate point3D ids: {index} records but only {} distinct ids", map.len()),
    })
}

pub(crate) fn write_cameras<'a, W: Write>(
    w: &mut W,
    cams: impl ExactSizeIterator<Item = &'a Camera>,
) -> std::io::Result<()> {
    let mut s = String::new();
    s.push_str("# Camera list with one line of data per camera:\n");
    s.push_str("#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
    let _ = writeln!(s, "# Number of cameras: {}", cams.len());
    for c in cams {
        let _ = write!(s, "{} {} {} {}", c.id, c.model.name(), c.width, c.height);
        for p in &c.params {
            s.push(' ');
            push_g17(&mut s, *p);
        }
        s.push('\n');
    }
    w.write_all(s.as_bytes())
}

pub(crate) fn write_images<'a, W: Write>(
    w: &mut W,
    images: impl ExactSizeIterator<Item = &'a Image>,
    mean_observations: f64,
    layout: ModelLayout,
) -> std::io::Result<()> {
    let mut s = String::new();
    s.push_str("# Image list with two lines of data per image:\n");
    s.push_str("#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n");
    s.push_str("#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
    let _ = write!(s, "# Number of images: {}, mean observations per image: ", images.len());
    push_g17(&mut s, mean_observations);
    s.push('\n');
    for im in images {
        let _ = write!(s, "{}", im.id);
        let (q, t) = pose_to_qvec(&im.cam_from_world, layout);
        for v in q.iter().chain(t.iter()) {
            s.push(' ');
            push_g17(&mut s, *v);
        }
        let _ = writeln!(s, " {} {}", im.camera_id, im.name);
        for (k, p) in im.points2d.iter().enumerate() {
            if k > 0 {
                s.push(' ');
            }
            push_g17(&mut s, p.xy.x);
            s.push(' ');
            push_g17(&mut s, p.xy.y);
            match p.point3d() {
                Some(id) => {
                    let _ = write!(s, " {id}");
                }
                None => s.push_str(" -1"),
            }
        }
        // COLMAP ≥ 3.12 ends each value with a space and then only moves the stream's write
        // position back over the last one, which leaves it in the output.
        if layout == ModelLayout::Colmap312 && !im.points2d.is_empty() {
            s.push(' ');
        }
        s.push('\n');
        if s.len() > 1 << 16 {
            w.write_all(s.as_bytes())?;
            s.clear();
        }
    }
    w.write_all(s.as_bytes())
}

pub(crate) fn write_points3d<'a, W: Write>(
    w: &mut W,
    points: impl ExactSizeIterator<Item = &'a Point3D>,
    mean_track_length: f64,
) -> std::io::Result<()> {
    let mut s = String::new();
    s.push_str("# 3D point list with one line of data per point:\n");
    s.push_str("#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n");
    let _ = write!(s, "# Number of points: {}, mean track length: ", points.len());
    push_g17(&mut s, mean_track_length);
    s.push('\n');
    for p in points {
        let _ = write!(s, "{}", p.id);
        for v in p.xyz.iter() {
            s.push(' ');
            push_g17(&mut s, *v);
        }
        let _ = write!(s, " {} {} {} ", p.rgb[0], p.rgb[1], p.rgb[2]);
        push_g17(&mut s, p.error);
        // COLMAP writes "ERROR " then the track elements, dropping only the track's last space:
        // a point without a track keeps the space after its error.
        s.push(' ');
        for (k, t) in p.track.iter().enumerate() {
            if k > 0 {
                s.push(' ');
            }
            let _ = write!(s, "{} {}", t.image_id, t.point2d_idx);
        }
        s.push('\n');
        if s.len() > 1 << 16 {
            w.write_all(s.as_bytes())?;
            s.clear();
        }
    }
    w.write_all(s.as_bytes())
}

/// Parses a whole `cameras.txt` held in memory (for fuzzing and tests).
pub fn parse_cameras(bytes: &[u8]) -> Result<BTreeMap<u32, Camera>, ModelError> {
    read_cameras(bytes, Path::new("cameras.txt"), None)
}

/// Parses a whole `images.txt` held in memory (COLMAP 3.8's handling of quaternions).
pub fn parse_images(bytes: &[u8]) -> Result<BTreeMap<u32, Image>, ModelError> {
    read_images(bytes, Path::new("images.txt"), ModelLayout::Colmap38, None)
}

/// Parses a whole `rigs.txt` held in memory.
pub fn parse_rigs(bytes: &[u8]) -> Result<BTreeMap<u32, Rig>, ModelError> {
    read_rigs(bytes, Path::new("rigs.txt"))
}

/// Parses a whole `frames.txt` held in memory.
pub fn parse_frames(bytes: &[u8]) -> Result<BTreeMap<u32, Frame>, ModelError> {
    read_frames(bytes, Path::new("frames.txt"))
}

fn parse_sensor<'t>(t: &mut impl Iterator<Item = &'t str>, what: &str) -> Result<SensorId, String> {
    let name = t.next().ok_or_else(|| format!("line ends before the {what} type"))?;
    let kind = SensorType::from_name(name)
        .ok_or_else(|| format!("unknown {what} type {name:?} (expected CAMERA, IMU or INVALID)"))?;
    let id: u32 = parse(t.next(), &format!("{what} id (integer)"))?;
    Ok(SensorId { kind, id })
}

fn parse_pose<'t>(t: &mut impl Iterator<Item = &'t str>, what: &str) -> Result<crate::geometry::Rigid3, String> {
    let mut v = [0.0; 7];
    for (k, n) in ["QW", "QX", "QY", "QZ", "TX", "TY", "TZ"].iter().enumerate() {
        v[k] = parse_f64(t.next(), &format!("{n} of {what}"))?;
    }
    qvec_to_pose([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]], ModelLayout::Colmap312)
}

pub(crate) fn read_rigs<R: BufRead>(r: R, path: &Path) -> Result<BTreeMap<u32, Rig>, ModelError> {
    let mut lines = Lines { r, path, line: String::new(), number: 0 };
    let mut rigs = BTreeMap::new();
    let mut index = 0u64;
    while lines.next_data()? {
        let rec = format!("rig #{index}");
        let rig = (|| {
            let mut t = lines.line.split_ascii_whitespace();
            let id: u32 = parse(t.next(), "rig id (integer)")?;
            let n: u64 = parse(t.next(), "number of sensors (integer)")?;
            let ref_sensor = if n > 0 { Some(parse_sensor(&mut t, "reference sensor")?) } else { None };
            let mut sensors = BTreeMap::new();
            for k in 1..n {
                let s = parse_sensor(&mut t, &format!("sensor {k}"))?;
                let pose = match t.next() {
                    Some("0") => None,
                    Some("1") => Some(parse_pose(&mut t, &format!("sensor {k}'s sensor_from_rig"))?),
                    Some(v) => return Err(format!("HAS_POSE of sensor {k} must be 0 or 1, found {v:?}")),
                    None => return Err(format!("line ends before HAS_POSE of sensor {k} (of {n} sensors)")),
                };
                if ref_sensor == Some(s) || sensors.insert(s, pose).is_some() {
                    return Err(format!("sensor {} {} listed twice", s.kind.name(), s.id));
                }
            }
            if t.next().is_some() {
                return Err(format!("more fields than the {n} sensors need"));
            }
            Ok(Rig { id, ref_sensor, sensors })
        })()
        .map_err(|m: String| lines.err(&rec, m))?;
        let id = rig.id;
        if rigs.insert(id, rig).is_some() {
            return Err(lines.err(&rec, format!("duplicate rig id {id}")));
        }
        index += 1;
    }
    Ok(rigs)
}

pub(crate) fn read_frames<R: BufRead>(r: R, path: &Path) -> Result<BTreeMap<u32, Frame>, ModelError> {
    let mut lines = Lines { r, path, line: String::new(), number: 0 };
    let mut frames = BTreeMap::new();
    let mut index = 0u64;
    while lines.next_data()? {
        let rec = format!("frame #{index}");
        let frame = (|| {
            let mut t = lines.line.split_ascii_whitespace();
            let id: u32 = parse(t.next(), "frame id (integer)")?;
            let rig_id: u32 = parse(t.next(), "rig id (integer)")?;
            let rig_from_world = parse_pose(&mut t, "rig_from_world")?;
            let n: u32 = parse(t.next(), "number of data ids (integer)")?;
            let mut data_ids = BTreeSet::new();
            for k in 0..n {
                let sensor = parse_sensor(&mut t, &format!("data id {k}'s sensor"))?;
                let id: u64 = parse(t.next(), &format!("DATA_ID of data id {k}"))?;
                if !data_ids.insert(DataId { sensor, id }) {
                    return Err(format!("data id {k} ({} {} {id}) listed twice", sensor.kind.name(), sensor.id));
                }
            }
            if t.next().is_some() {
                return Err(format!("more fields than the {n} data ids need"));
            }
            Ok(Frame { id, rig_id, rig_from_world, data_ids })
        })()
        .map_err(|m: String| lines.err(&rec, m))?;
        let id = frame.id;
        if frames.insert(id, frame).is_some() {
            return Err(lines.err(&rec, format!("duplicate frame id {id}")));
        }
        index += 1;
    }
    Ok(frames)
}

fn push_pose(s: &mut String, pose: &crate::geometry::Rigid3) {
    let (q, t) = pose_to_qvec(pose, ModelLayout::Colmap312);
    for (k, v) in q.iter().chain(t.iter()).enumerate() {
        if k > 0 {
            s.push(' ');
        }
        push_g17(s, *v);
    }
}

pub(crate) fn write_rigs<'a, W: Write>(w: &mut W, rigs: impl ExactSizeIterator<Item = &'a Rig>) -> std::io::Result<()> {
    let mut s = String::new();
    s.push_str("# Rig calib list with one line of data per calib:\n");
    s.push_str(
        "#   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as (SENSOR_TYPE, SENSOR_ID, HAS_POSE, \
         [QW, QX, QY, QZ, TX, TY, TZ])\n",
    );
    let _ = writeln!(s, "# Number of rigs: {}", rigs.len());
    for rig in rigs {
        let _ = write!(s, "{} {}", rig.id, rig.num_sensors());
        if let Some(r) = &rig.ref_sensor {
            let _ = write!(s, " {} {}", r.kind.name(), r.id);
        }
        for (sensor, pose) in &rig.sensors {
            let _ = write!(s, " {} {} ", sensor.kind.name(), sensor.id);
            match pose {
                Some(p) => {
                    s.push_str("1 ");
                    push_pose(&mut s, p);
                }
                None => s.push('0'),
            }
        }
        s.push('\n');
    }
    w.write_all(s.as_bytes())
}

pub(crate) fn write_frames<'a, W: Write>(
    w: &mut W,
    frames: impl ExactSizeIterator<Item = &'a Frame>,
) -> std::io::Result<()> {
    let mut s = String::new();
    s.push_str("# Frame list with one line of data per frame:\n");
    s.push_str(
        "#   FRAME_ID, RIG_ID, RIG_FROM_WORLD[QW, QX, QY, QZ, TX, TY, TZ], NUM_DATA_IDS, DATA_IDS[] as \
         (SENSOR_TYPE, SENSOR_ID, DATA_ID)\n",
    );
    let _ = writeln!(s, "# Number of frames: {}", frames.len());
    for f in frames {
        let _ = write!(s, "{} {} ", f.id, f.rig_id);
        push_pose(&mut s, &f.rig_from_world);
        let _ = write!(s, " {}", f.data_ids.len());
        for d in &f.data_ids {
            let _ = write!(s, " {} {} {}", d.sensor.kind.name(), d.sensor.id, d.id);
        }
        s.push('\n');
        if s.len() > 1 << 16 {
            w.write_all(s.as_bytes())?;
            s.clear();
        }
    }
    w.write_all(s.as_bytes())
}

/// Parses a whole `points3D.txt` held in memory.
pub fn parse_points3d(bytes: &[u8]) -> Result<BTreeMap<u64, Point3D>, ModelError> {
    read_points3d(bytes, Path::new("points3D.txt"), None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn g17_matches_printf() {
        // Values printed by COLMAP 3.8 / glibc `%.17g`.
        let cases = [
            (500.1, "500.10000000000002"),
            (320.5, "320.5"),
            (0.0, "0"),
            (-0.0, "-0"),
            (1.0 / 3.0, "0.33333333333333331"),
            (2e-7, "1.9999999999999999e-07"),
            (1e16, "10000000000000000"),
            (123456789012345678.0, "1.2345678901234568e+17"),
            (1e300, "1.0000000000000001e+300"),
            (5e-324, "4.9406564584124654e-324"),
            (1e-4, "0.0001"),
            (1e17, "1e+17"),
            (0.1, "0.10000000000000001"),
            (-1.0, "-1"),
            (1e-5, "1.0000000000000001e-05"),
        ];
        for (v, s) in cases {
            assert_eq!(g17(v), s, "{v:e}");
        }
    }
}
