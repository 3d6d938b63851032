//! Depth maps per video frame: DPT's `.pfm` in millimetres (as Ego4D's depth step writes it,
//! bottom row first) or `.npy` (H×W, metres). A folder is indexed by the frame number in each
//! file name (`color_0000861.pfm`, `frame_000861.npy`); files are read when first needed. Maps
//! of another size than the frame are resized bilinearly with aligned corners, as Ego4D's
//! `run.py` does with `torch.nn.functional.interpolate(..., align_corners=True)`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Reading an input file failed.
pub type DepthError = crate::io_util::FileError;

fn fmt_err(path: &Path, msg: impl Into<String>) -> DepthError {
    DepthError::Format { path: path.into(), msg: msg.into() }
}

/// A depth map in metres, row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DepthMap {
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear resize with aligned corners (`align_corners=True`).
    pub fn resized(&self, width: usize, height: usize) -> DepthMap {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let sx = if width > 1 { (self.width - 1) as f64 / (width - 1) as f64 } else { 0.0 };
        let sy = if height > 1 { (self.height - 1) as f64 / (height - 1) as f64 } else { 0.0 };
        let mut data = Vec::with_capacity(width * height);
        for j in 0..height {
            let y = j as f64 * sy;
            let y0 = (y.floor() as usize).min(self.height - 1);
            let y1 = (y0 + 1).min(self.height - 1);
            let fy = y - y0 as f64;
            for i in 0..width {
                let x = i as f64 * sx;
                let x0 = (x.floor() as usize).min(self.width - 1);
                let x1 = (x0 + 1).min(self.width - 1);
                let fx = x - x0 as f64;
                let top = self.at(x0, y0) as f64 * (1.0 - fx) + self.at(x1, y0) as f64 * fx;
                let bot = self.at(x0, y1) as f64 * (1.0 - fx) + self.at(x1, y1) as f64 * fx;
                data.push((top * (1.0 - fy) + bot * fy) as f32);
            }
        }
        DepthMap { width, height, data }
    }

    /// The median depth (numpy's `np.median`) over the pixels of the box `[x1, x2) × [y1, y2)`
    /// (clamped to the map; fractional edges widen to whole pixels). `None` when the box holds
    /// no finite positive depth.
    pub fn box_median(&self, x1: f64, x2: f64, y1: f64, y2: f64) -> Option<f64> {
        let cx = |v: f64, hi: usize| (v.max(0.0).min(hi as f64)) as usize;
        let (c0, c1) = (cx(x1.floor(), self.width), cx(x2.ceil(), self.width));
        let (r0, r1) = (cx(y1.floor(), self.height), cx(y2.ceil(), self.height));
        if c0 >= c1 || r0 >= r1 {
            return None;
        }
        // Finite positive f32 values order exactly as their bit patterns do as integers
        // (0 < bits < +inf's), so the selection runs on u32, in a buffer reused between calls.
        // Invalid values (0, negative, inf, NaN) become u32::MAX instead of being filtered out:
        // the copy stays branch-free, and they sort after every valid value, so the k-th
        // smallest of the buffer is the k-th smallest valid value for every k < n.
        const INF: u32 = 0x7f80_0000;
        SCRATCH.with(|buf| {
            let mut vals = buf.borrow_mut();
            vals.clear();
            for r in r0..r1 {
                let row = &self.data[r * self.width + c0..r * self.width + c1];
                vals.extend(row.iter().map(|d| {
                    let b = d.to_bits();
                    if b.wrapping_sub(1) < INF - 1 { b } else { u32::MAX }
                }));
            }
            // u32::MAX is a NaN's pattern, never a valid depth: it marks exactly the invalid ones.
            let n = vals.len() - vals.iter().filter(|&&b| b == u32::MAX).count();
            if n == 0 {
                return None;
            }
            let (lo_part, hi, _) = vals.select_nth_unstable(n / 2);
            let hi = f32::from_bits(*hi) as f64;
            if n % 2 == 1 {
                return Some(hi);
            }
            let lo = f32::from_bits(*lo_part.iter().max().unwrap()) as f64;
            Some((lo + hi) / 2.0)
        })
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Reads a PFM (`Pf` grey or `PF` colour, first channel) into top-row-first values, unscaled.
pub fn read_pfm(path: &Path) -> Result<DepthMap, DepthError> {
    let bytes = std::fs::read(path).map_err(|source| DepthError::Io { path: path.into(), source })?;
    parse_pfm(&bytes).map_err(|m| fmt_err(path, m))
}

pub fn parse_pfm(bytes: &[u8]) -> Result<DepthMap, String> {
    let mut pos = 0;
    let mut line = || -> Result<String, String> {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').ok_or("truncated PFM header")? + pos;
        let s = std::str::from_utf8(&bytes[pos..end]).map_err(|_| "PFM header is not ASCII")?.trim().to_string();
        pos = end + 1;
        Ok(s)
    };
    let channels = match line()?.as_str() {
        "Pf" => 1,
        "PF" => 3,
        h => return Err(format!("not a PFM file (header {h:?}, expected Pf or PF)")),
    };
    let dims = line()?;
    let mut it = dims.split_whitespace().map(str::parse::<usize>);
    let (Some(Ok(w)), Some(Ok(h)), None) = (it.next(), it.next(), it.next()) else {
        return Err(format!("malformed PFM size line {dims:?}"));
    };
    let scale: f64 = line()?.parse().map_err(|_| "malformed PFM scale line")?;
    let little = scale < 0.0;
    let n = w.checked_mul(h).and_then(|n| n.checked_mul(channels)).ok_or("PFM size overflows")?;
    let need = n.checked_mul(4).ok_or("PFM size overflows")?;
    let body = &bytes[pos..];
    if body.len() < need {
        return Err(format!("PFM data truncated: {w}×{h}×{channels} floats need {need} bytes, found {}", body.len()));
    }
    let mut data = vec![0f32; w * h];
    for row in 0..h {
        // PFM stores the bottom row first.
        let dst = h - 1 - row;
        for col in 0..w {
            let k = ((row * w + col) * channels) * 4;
            let b = [body[k], body[k + 1], body[k + 2], body[k + 3]];
            data[dst * w + col] = if little { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
        }
    }
    Ok(DepthMap { width: w, height: h, data })
}

/// Writes a grey little-endian PFM (bottom row first).
pub fn pfm_bytes(map: &DepthMap) -> Vec<u8> {
    let mut out = format!("Pf\n{} {}\n-1.000000\n", map.width, map.height).into_bytes();
    for row in (0..map.height).rev() {
        for v in &map.data[row * map.width..(row + 1) * map.width] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Reads an (H, W) or (H, W, 1) float npy.
pub fn read_npy(path: &Path) -> Result<DepthMap, DepthError> {
    let bytes = std::fs::read(path).map_err(|source| DepthError::Io { path: path.into(), source })?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| fmt_err(path, format!("not an npy file: {e}")))?;
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let (h, w) = match shape.as_slice() {
        [h, w] | [h, w, 1] => (*h, *w),
        s => return Err(fmt_err(path, format!("expected a depth map of shape (H, W), found {s:?}"))),
    };
    let is_f32 = matches!(npy.dtype(), npyz::DType::Plain(t) if t.size_field() == 4);
    let data: Vec<f32> = if is_f32 {
        npy.into_vec::<f32>().map_err(|e| fmt_err(path, format!("expected float32/float64: {e}")))?
    } else {
        npy.into_vec::<f64>()
            .map_err(|e| fmt_err(path, format!("expected float32/float64: {e}")))?
            .into_iter()
            .map(|v| v as f32)
            .collect()
    };
    if data.len() != w * h {
        return Err(fmt_err(path, format!("{} values for shape ({h}, {w})", data.len())));
    }
    Ok(DepthMap { width: w, height: h, data })
}

/// Reads one depth file into metres: `.pfm` is millimetres, `.npy` metres.
pub fn read_depth_m(path: &Path) -> Result<DepthMap, DepthError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("pfm") => {
            let mut m = read_pfm(path)?;
            m.data.iter_mut().for_each(|v| *v /= 1000.0);
            Ok(m)
        }
        Some("npy") => read_npy(path),
        _ => Err(fmt_err(path, "expected a .pfm (millimetres) or .npy (metres) depth file")),
    }
}

/// Depth maps by video frame: from a folder (read on demand and cached) or given in memory.
#[derive(Debug, Default)]
pub struct DepthStore {
    files: HashMap<usize, PathBuf>,
    maps: HashMap<usize, DepthMap>,
}

impl DepthStore {
    /// Indexes `dir`: every `.pfm` / `.npy` with a frame number in its name (`.npy` wins when
    /// both exist: it is metres without conversion).
    pub fn open(dir: &Path) -> Result<Self, DepthError> {
        let rd = std::fs::read_dir(dir).map_err(|source| DepthError::Io { path: dir.into(), source })?;
        let mut files: HashMap<usize, PathBuf> = HashMap::new();
        for e in rd {
            let e = e.map_err(|source| DepthError::Io { path: dir.into(), source })?;
            let p = e.path();
            let ext = p.extension().and_then(|x| x.to_str()).unwrap_or("");
            if ext != "pfm" && ext != "npy" {
                continue;
            }
            let Some(name) = p.file_name().and_then(|n| n.to_str()) else { continue };
            let Some(frame) = crate::poses::frame_index_from_name(name) else { continue };
            let keep_old = files.get(&frame).is_some_and(|old| old.extension().is_some_and(|x| x == "npy"));
            if !keep_old {
                files.insert(frame, p);
            }
        }
        Ok(DepthStore { files, maps: HashMap::new() })
    }

    pub fn from_maps(maps: HashMap<usize, DepthMap>) -> Self {
        DepthStore { files: HashMap::new(), maps }
    }

    pub fn num_frames(&self) -> usize {
        self.files.keys().chain(self.maps.keys()).collect::<std::collections::HashSet<_>>().len()
    }

    /// The depth map of `frame` at the frame's size, `Ok(None)` when there is none.
    pub fn get(&mut self, frame: usize, width: usize, height: usize) -> Result<Option<&DepthMap>, DepthError> {
        let need_load = match self.maps.get(&frame) {
            Some(m) => m.width != width || m.height != height,
            None => true,
        };
        if need_load {
            let m = match self.maps.remove(&frame) {
                Some(m) => m,
                None => match self.files.get(&frame) {
                    Some(p) => read_depth_m(p)?,
                    None => return Ok(None),
                },
            };
            self.maps.insert(frame, m.resized(width, height));
        }
        Ok(self.maps.get(&frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_round_trip_and_orientation() {
        let m = DepthMap { width: 3, height: 2, data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0] };
        let back = parse_pfm(&pfm_bytes(&m)).unwrap();
        assert_eq!(back, m);
        // The first stored row is the bottom one.
        let b = pfm_bytes(&m);
        let body = &b[b.len() - 24..];
        assert_eq!(f32::from_le_bytes([body[0], body[1], body[2], body[3]]), 4.0);
        assert!(parse_pfm(b"Pf\n3 2\n-1\n\0\0").unwrap_err().contains("truncated"));
        assert!(parse_pfm(b"P6\n3 2\n").unwrap_err().contains("not a PFM"));
    }

    #[test]
    fn median_and_resize() {
        use crate::geometry::robust::median_in_place;
        assert_eq!(median_in_place(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_in_place(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        let m = DepthMap { width: 2, height: 2, data: vec![0.0, 1.0, 2.0, 3.0] };
        let r = m.resized(3, 3);
        assert_eq!(r.data, vec![0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.0, 2.5, 3.0]);
        let d = DepthMap { width: 4, height: 1, data: vec![1.0, 2.0, 3.0, 10.0] };
        assert_eq!(d.box_median(0.0, 3.0, 0.0, 1.0), Some(2.0));
        assert_eq!(d.box_median(-5.0, 2.5, 0.0, 1.0), Some(2.0));
        assert_eq!(d.box_median(4.0, 9.0, 0.0, 1.0), None);
    }

    #[test]
    fn box_median_skips_invalid_depths_like_a_filtered_median() {
        use crate::geometry::robust::median_in_place;
        let bad = [0.0, -0.0, -1.5, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, -f32::NAN];
        let mut seed = 12345u64;
        for case in 0..300 {
            let (w, h) = (1 + case % 9, 1 + case % 7);
            let data: Vec<f32> = (0..w * h)
                .map(|_| {
                    seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    let r = (seed >> 33) as usize;
                    if r.is_multiple_of(4) {
                        bad[r % bad.len()]
                    } else {
                        f32::MIN_POSITIVE * (1 + r % 3) as f32 + (r % 1000) as f32
                    }
                })
                .collect();
            let m = DepthMap { width: w, height: h, data: data.clone() };
            let mut valid: Vec<f64> = data.iter().filter(|d| d.is_finite() && **d > 0.0).map(|&d| d as f64).collect();
            assert_eq!(
                m.box_median(0.0, w as f64, 0.0, h as f64),
                median_in_place(&mut valid),
                "case {case}: {data:?}"
            );
        }
    }
}
