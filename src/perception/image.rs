//! Depth images on disk: 16-bit PNG in millimetres (what RGB-D drivers save;
//! 0 = no return), or safetensors with a float32 `depth` [H, W] in metres.

use std::path::Path;

use crate::error::{Error, Result};
use crate::perception::camera::Intrinsics;

fn bad(path: &Path, message: String) -> Error {
    Error::Format {
        what: format!("depth image {}", path.display()),
        message,
    }
}

/// Reads a depth image (metres, row-major) of the size `k` says.
pub fn load_depth(path: &Path, k: &Intrinsics) -> Result<Vec<f32>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let is_st = path.extension().and_then(|e| e.to_str()) == Some("safetensors");
    let (w, h, depth) = if is_st {
        let st = crate::tensor_file::deserialize(&bytes).map_err(|e| bad(path, e))?;
        let t = st.tensor("depth").map_err(|_| {
            bad(
                path,
                "missing tensor \"depth\" ([H, W] float32, metres)".into(),
            )
        })?;
        if t.dtype() != safetensors::Dtype::F32 || t.shape().len() != 2 {
            return Err(bad(
                path,
                format!(
                    "depth is {:?} {:?}; expected float32 [H, W]",
                    t.dtype(),
                    t.shape()
                ),
            ));
        }
        let (h, w) = (t.shape()[0], t.shape()[1]);
        (w, h, bytemuck::pod_collect_to_vec::<u8, f32>(t.data()))
    } else {
        let img = image::load_from_memory(&bytes).map_err(|e| bad(path, e.to_string()))?;
        let image::DynamicImage::ImageLuma16(img) = img else {
            return Err(bad(
                path,
                "expected a 16-bit single-channel PNG in millimetres".into(),
            ));
        };
        let (w, h) = img.dimensions();
        (
            w as usize,
            h as usize,
            img.into_raw()
                .into_iter()
                .map(|mm| mm as f32 / 1000.0)
                .collect(),
        )
    };
    if (w, h) != (k.width as usize, k.height as usize) {
        return Err(bad(
            path,
            format!(
                "{w} × {h} pixels; the intrinsics are {} × {}",
                k.width, k.height
            ),
        ));
    }
    if let Some(i) = depth.iter().position(|v| !v.is_finite() || *v < 0.0) {
        return Err(bad(path, format!("pixel {i} holds {}", depth[i])));
    }
    Ok(depth)
}

/// Writes a depth image (metres) as a 16-bit PNG in millimetres (saturating at 65.535 m).
pub fn save_depth_png(depth: &[f32], width: u32, height: u32, path: &Path) -> Result<()> {
    let mm: Vec<u16> = depth
        .iter()
        .map(|&z| (z * 1000.0).round().clamp(0.0, 65535.0) as u16)
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width, height, mm)
        .ok_or_else(|| {
            Error::shape("depth image", width as usize * height as usize, depth.len())
        })?;
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| bad(path, e.to_string()))?;
    crate::fsutil::write_atomic(path, &bytes)
}
