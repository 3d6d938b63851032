//! File writers of the generator: JPEG frames, depth as PFM (millimetres, like the DPT output
//! Ego4D's VQ3D baseline reads) and as npy (metres), and the ground-truth COLMAP model.

use std::io::Write;
use std::path::Path;

use crate::colmap::model::{Camera, Image, Reconstruction};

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

/// Writes a COLMAP binary model (cameras, images without 2D points, no 3D points).
pub fn write_model_bin(rec: &Reconstruction, dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let mut cams = Vec::new();
    cams.extend_from_slice(&(rec.cameras.len() as u64).to_le_bytes());
    for c in rec.cameras.values() {
        write_camera(&mut cams, c);
    }
    crate::io_util::write_bytes_atomic(&dir.join("cameras.bin"), &cams)?;
    let mut imgs = Vec::new();
    imgs.extend_from_slice(&(rec.images.len() as u64).to_le_bytes());
    for im in rec.images.values() {
        write_image(&mut imgs, im);
    }
    crate::io_util::write_bytes_atomic(&dir.join("images.bin"), &imgs)?;
    crate::io_util::write_bytes_atomic(&dir.join("points3D.bin"), &0u64.to_le_bytes())
}

fn write_camera(out: &mut Vec<u8>, c: &Camera) {
    out.extend_from_slice(&c.id.to_le_bytes());
    out.extend_from_slice(&c.model.id().to_le_bytes());
    out.extend_from_slice(&c.width.to_le_bytes());
    out.extend_from_slice(&c.height.to_le_bytes());
    for p in &c.params {
        out.extend_from_slice(&p.to_le_bytes());
    }
}

fn write_image(out: &mut Vec<u8>, im: &Image) {
    out.extend_from_slice(&im.id.to_le_bytes());
    let q = im.cam_from_world.rotation.quaternion();
    for v in [q.w, q.i, q.j, q.k] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in im.cam_from_world.translation.iter() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&im.camera_id.to_le_bytes());
    out.extend_from_slice(im.name.as_bytes());
    out.push(0);
    out.extend_from_slice(&(im.points2d.len() as u64).to_le_bytes());
    for p in &im.points2d {
        out.extend_from_slice(&p.xy.x.to_le_bytes());
        out.extend_from_slice(&p.xy.y.to_le_bytes());
        out.extend_from_slice(&p.point3d_id.unwrap_or(crate::colmap::model::INVALID_POINT3D_ID).to_le_bytes());
    }
}
