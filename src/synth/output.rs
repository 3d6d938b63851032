//! File writers of the generator: JPEG frames, depth as PFM (millimetres, like the DPT output
//! Ego4D's VQ3D baseline reads) and as npy (metres), and the ground-truth COLMAP model.

/// JPEG-encodes an RGB image.
pub fn jpeg_bytes(rgb: &[u8], width: usize, height: usize, quality: u8) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality);
    image::ImageEncoder::write_image(enc, rgb, width as u32, height as u32, image::ExtendedColorType::Rgb8)
        .map_err(std::io::Error::other)?;
    Ok(buf)
}

/// A greyscale PFM (`Pf`, little-endian: negative scale, rows stored bottom to top) of
/// `depth_m` × 1000, i.e. millimetres, as DPT writes Ego4D's depth maps (the depth maps'
/// own writer, [`crate::vq3d::depth::pfm_bytes`]).
pub fn pfm_mm_bytes(depth_m: &[f32], width: usize, height: usize) -> Vec<u8> {
    let data = depth_m.iter().map(|d| d * 1000.0).collect();
    crate::vq3d::depth::pfm_bytes(&crate::vq3d::depth::DepthMap { width, height, data })
}

/// Depth in metres as an (H, W) float32 npy.
pub fn npy_m_bytes(depth_m: &[f32], width: usize, height: usize) -> std::io::Result<Vec<u8>> {
    crate::poses::npy_bytes(&[height as u64, width as u64], depth_m.iter().copied())
}
