//! File writers of the generator: JPEG frames, depth as PFM (millimetres, like the DPT output
//! Ego4D's VQ3D baseline reads) and as npy (metres), and the ground-truth COLMAP model.

use std::io::Write;

/// JPEG-encodes an RGB image.
pub fn jpeg_bytes(rgb: &[u8], width: usize, height: usize, quality: u8) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality);
    image::ImageEncoder::write_image(enc, rgb, width as u32, height as u32, image::ExtendedColorType::Rgb8)
        .map_err(std::io::Error::other)?;
    Ok(buf)
}

/// A greyscale PFM (`Pf`, little-endian: negative scale, rows stored bottom to top) of
/// `depth_m` × 1000, i.e. millimetres, as DPT writes Ego4D's depth maps.
pub fn pfm_mm_bytes(depth_m: &[f32], width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(depth_m.len() * 4 + 32);
    write!(out, "Pf\n{width} {height}\n-1.000000\n").unwrap();
    for y in (0..height).rev() {
        for &d in &depth_m[y * width..(y + 1) * width] {
            out.extend_from_slice(&(d * 1000.0).to_le_bytes());
        }
    }
    out
}

/// Parses a PFM written by [`pfm_mm_bytes`] (or DPT) back into row-major top-to-bottom values.
pub fn read_pfm(bytes: &[u8]) -> Result<(usize, usize, Vec<f32>), String> {
    let mut lines = Vec::new();
    let mut pos = 0;
    for _ in 0..3 {
        let end = bytes[pos..].iter().position(|&b| b == b'\n').ok_or("truncated PFM header")? + pos;
        lines.push(std::str::from_utf8(&bytes[pos..end]).map_err(|_| "PFM header is not ASCII")?.trim().to_string());
        pos = end + 1;
    }
    if lines[0] != "Pf" {
        return Err(format!("expected a greyscale PFM ('Pf'), found '{}'", lines[0]));
    }
    let dims: Vec<usize> = lines[1].split_whitespace().filter_map(|s| s.parse().ok()).collect();
    let [w, h] = dims[..] else { return Err(format!("bad PFM size line '{}'", lines[1])) };
    let scale: f32 = lines[2].parse().map_err(|_| format!("bad PFM scale '{}'", lines[2]))?;
    let data = &bytes[pos..];
    if data.len() != w * h * 4 {
        return Err(format!("PFM {w}×{h} needs {} data bytes, found {}", w * h * 4, data.len()));
    }
    let mut out = vec![0.0f32; w * h];
    for (i, c) in data.chunks_exact(4).enumerate() {
        let b = [c[0], c[1], c[2], c[3]];
        let v = if scale < 0.0 { f32::from_le_bytes(b) } else { f32::from_be_bytes(b) };
        let (row, col) = (i / w, i % w);
        out[(h - 1 - row) * w + col] = v;
    }
    Ok((w, h, out))
}

/// Depth in metres as an (H, W) float32 npy.
pub fn npy_m_bytes(depth_m: &[f32], width: usize, height: usize) -> std::io::Result<Vec<u8>> {
    crate::poses::npy_bytes(&[height as u64, width as u64], depth_m.iter().copied())
}
