//! The binary records COLMAP ≥ 3.12 added: `rigs.bin` and `frames.bin`, read and written with
//! the same bounded reader and chunked writer as the 3.8 files of the parent module.

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::path::Path;

use super::*;
impl<R: Read> BinReader<R> {
    fn sensor(&mut self, what: &str) -> Result<SensorId, ModelError> {
        let at = self.pos();
        let t = self.i32(&format!("{what} type (i32)"))?;
        let kind = SensorType::from_i32(t)
            .ok_or_else(|| self.err(at, format!("unknown sensor type {t} (known: -1 INVALID, 0 CAMERA, 1 IMU)")))?;
        let id = self.u32(&format!("{what} id (u32)"))?;
        Ok(SensorId { kind, id })
    }

    fn pose(&mut self, what: &str) -> Result<crate::geometry::Rigid3, ModelError> {
        let at = self.pos();
        let q = self.f64s::<4>(&format!("{what} quaternion qw qx qy qz (f64)"))?;
        let t = self.f64s::<3>(&format!("{what} translation tx ty tz (f64)"))?;
        qvec_to_pose(q, t, ModelLayout::Colmap312).map_err(|m| self.err(at, m))
    }
}

pub(crate) fn read_rigs<R: Read>(r: R, len: u64, path: &Path) -> Result<BTreeMap<u32, Rig>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    let n = rd.count("number of rigs", 8)?;
    let mut rigs = BTreeMap::new();
    for i in 0..n {
        rd.record("rig", i);
        let start = rd.pos();
        let id = rd.u32("rig id (u32)")?;
        rd.id = Some(id as u64);
        let count_at = rd.pos();
        let num_sensors = rd.u32("number of sensors (u32)")? as u64;
        // Reference sensor 8 bytes, each other sensor at least 9.
        if num_sensors > 0 && 8 + (num_sensors - 1) * 9 > rd.remaining() {
            return Err(rd.err(
                count_at,
                format!("number of sensors is {num_sensors}, more than the {} bytes left can hold", rd.remaining()),
            ));
        }
        let ref_sensor = if num_sensors > 0 { Some(rd.sensor("reference sensor")?) } else { None };
        let mut sensors = BTreeMap::new();
        for k in 1..num_sensors {
            let s_at = rd.pos();
            let sensor = rd.sensor(&format!("sensor {k}"))?;
            let flag_at = rd.pos();
            let [has_pose] = rd.array::<1>("has_pose flag (u8)")?;
            let pose = match has_pose {
                0 => None,
                1 => Some(rd.pose(&format!("sensor {k} sensor_from_rig"))?),
                v => return Err(rd.err(flag_at, format!("has_pose flag must be 0 or 1, found {v}"))),
            };
            if ref_sensor == Some(sensor) || sensors.insert(sensor, pose).is_some() {
                return Err(rd.err(s_at, format!("sensor {} {} listed twice", sensor.kind.name(), sensor.id)));
            }
        }
        if rigs.insert(id, Rig { id, ref_sensor, sensors }).is_some() {
            return Err(rd.err(start, format!("duplicate rig id {id}")));
        }
    }
    rd.kind = "end of file";
    rd.finish()?;
    Ok(rigs)
}

pub(crate) fn read_frames<R: Read>(r: R, len: u64, path: &Path) -> Result<BTreeMap<u32, Frame>, ModelError> {
    let mut rd = BinReader::new(r, len, path);
    let n = rd.count("number of frames", 4 + 4 + 56 + 4)?;
    let mut frames = BTreeMap::new();
    for i in 0..n {
        rd.record("frame", i);
        let start = rd.pos();
        let id = rd.u32("frame id (u32)")?;
        rd.id = Some(id as u64);
        let rig_id = rd.u32("rig id (u32)")?;
        let rig_from_world = rd.pose("rig_from_world")?;
        let count_at = rd.pos();
        let nd = rd.u32("number of data ids (u32)")? as u64;
        if nd * 16 > rd.remaining() {
            return Err(rd.err(
                count_at,
                format!(
                    "number of data ids is {nd}, but the {} bytes left in the file hold at most {} (16 bytes each)",
                    rd.remaining(),
                    rd.remaining() / 16
                ),
            ));
        }
        let mut data_ids = std::collections::BTreeSet::new();
        for k in 0..nd {
            let d_at = rd.pos();
            let sensor = rd.sensor(&format!("data id {k} sensor"))?;
            let data = rd.u64(&format!("data id {k} (u64)"))?;
            if !data_ids.insert(DataId { sensor, id: data }) {
                return Err(
                    rd.err(d_at, format!("data id {k} ({} {} {data}) listed twice", sensor.kind.name(), sensor.id))
                );
            }
        }
        if frames.insert(id, Frame { id, rig_id, rig_from_world, data_ids }).is_some() {
            return Err(rd.err(start, format!("duplicate frame id {id}")));
        }
    }
    rd.kind = "end of file";
    rd.finish()?;
    Ok(frames)
}

fn push_pose(b: &mut Vec<u8>, pose: &crate::geometry::Rigid3) {
    let (q, t) = pose_to_qvec(pose, ModelLayout::Colmap312);
    for v in q.iter().chain(t.iter()) {
        b.extend_from_slice(&v.to_le_bytes());
    }
}

fn push_sensor(b: &mut Vec<u8>, s: &SensorId) {
    b.extend_from_slice(&s.kind.to_i32().to_le_bytes());
    b.extend_from_slice(&s.id.to_le_bytes());
}

pub(crate) fn write_rigs<'a, W: Write>(w: &mut W, rigs: impl ExactSizeIterator<Item = &'a Rig>) -> std::io::Result<()> {
    let mut out = ChunkWriter::new(w, 8 + rigs.len() * 16);
    out.buf.extend_from_slice(&(rigs.len() as u64).to_le_bytes());
    for rig in rigs {
        let b = &mut out.buf;
        b.extend_from_slice(&rig.id.to_le_bytes());
        b.extend_from_slice(&(rig.num_sensors() as u32).to_le_bytes());
        if let Some(r) = &rig.ref_sensor {
            push_sensor(b, r);
        }
        for (s, pose) in &rig.sensors {
            push_sensor(b, s);
            b.push(pose.is_some() as u8);
            if let Some(p) = pose {
                push_pose(b, p);
            }
        }
        out.record_done()?;
    }
    out.finish()
}

pub(crate) fn write_frames<'a, W: Write>(
    w: &mut W,
    frames: impl ExactSizeIterator<Item = &'a Frame>,
) -> std::io::Result<()> {
    let mut out = ChunkWriter::new(w, 8 + frames.len() * 84);
    out.buf.extend_from_slice(&(frames.len() as u64).to_le_bytes());
    for f in frames {
        let b = &mut out.buf;
        b.extend_from_slice(&f.id.to_le_bytes());
        b.extend_from_slice(&f.rig_id.to_le_bytes());
        push_pose(b, &f.rig_from_world);
        b.extend_from_slice(&(f.data_ids.len() as u32).to_le_bytes());
        for d in &f.data_ids {
            push_sensor(b, &d.sensor);
            b.extend_from_slice(&d.id.to_le_bytes());
        }
        out.record_done()?;
    }
    out.finish()
}
