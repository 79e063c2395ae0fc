//! The readers of a captured frame: colour (PNG, JPEG), depth (16-bit PNG, float `.npy`),
//! intrinsics with lens distortion (JSON, ROS `CameraInfo` YAML), instance masks and their
//! labels; undistortion to the ideal pinhole and temporal depth fusion. Every header is checked
//! before anything is allocated for it.

use super::CaptureError;
use crate::scene::Intrinsics;
use std::path::Path;

/// Lens distortion, OpenCV's Brown–Conrady model: radial `k1..k6` (rational), tangential `p1, p2`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    pub k: [f64; 6],
    pub p: [f64; 2],
}

/// Lens distortion a camera description gives that we cannot model.
#[derive(Debug, thiserror::Error)]
pub enum DistortionError {
    #[error("{0} distortion coefficients; expected 4, 5 (plumb_bob) or 8 (rational_polynomial)")]
    CoefficientCount(usize),
    #[error("distortion model '{0}' is not supported (use plumb_bob or rational_polynomial)")]
    UnknownModel(String),
}

impl Distortion {
    /// From a ROS `CameraInfo` / OpenCV model name and coefficients `k1 k2 p1 p2 [k3 [k4 k5 k6]]`.
    pub fn from_coefficients(model: &str, d: &[f64]) -> Result<Distortion, DistortionError> {
        let mut dist = Distortion::default();
        match (model, d.len()) {
            (_, 0) => {}
            ("plumb_bob" | "rational_polynomial" | "opencv", n) if n == 4 || n == 5 || n == 8 => {
                dist.k[0] = d[0];
                dist.k[1] = d[1];
                dist.p = [d[2], d[3]];
                if n >= 5 {
                    dist.k[2] = d[4];
                }
                if n == 8 {
                    dist.k[3..6].copy_from_slice(&d[5..8]);
                }
            }
            ("plumb_bob" | "rational_polynomial" | "opencv", n) => {
                return Err(DistortionError::CoefficientCount(n))
            }
            (other, _) => return Err(DistortionError::UnknownModel(other.to_string())),
        }
        Ok(dist)
    }

    pub fn is_none(&self) -> bool {
        self.k.iter().chain(&self.p).all(|v| *v == 0.0)
    }

    /// Ideal normalised coordinates -> distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let [p1, p2] = self.p;
        let r2 = x * x + y * y;
        let radial =
            (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Distorted -> ideal normalised coordinates (fixed-point iteration, as OpenCV does).
    pub fn undistort(&self, xd: f64, yd: f64) -> (f64, f64) {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..20 {
            let (dx, dy) = self.distort(x, y);
            x -= dx - xd;
            y -= dy - yd;
        }
        (x, y)
    }
}

/// A camera as captured: pinhole intrinsics and distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub intrinsics: Intrinsics,
    pub distortion: Distortion,
}

/// Instance masks from an external segmenter (LISA, Grounded-SAM, ...): per-pixel ids (0 =
/// none) and, where it named them, a label per id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExternalMasks {
    pub ids: Vec<u16>,
    pub labels: std::collections::BTreeMap<u16, String>,
}

pub(super) fn read_err(path: &Path, detail: impl std::fmt::Display) -> CaptureError {
    CaptureError::Read {
        path: path.display().to_string(),
        detail: detail.to_string(),
    }
}

/// Reads a colour image: PNG (8-bit grey, RGB or RGBA) or JPEG. Returns (width, height, rgb8).
pub fn read_color(path: &Path) -> Result<(u32, u32, Vec<u8>), CaptureError> {
    let bytes = std::fs::read(path).map_err(|e| read_err(path, e))?;
    decode_color(path, &bytes)
}

/// [`read_color`] of bytes already read (`path` only names them in errors).
pub fn decode_color(path: &Path, bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), CaptureError> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        let mut dec = zune_jpeg::JpegDecoder::new(zune_core::bytestream::ZCursor::new(&bytes));
        dec.decode_headers()
            .map_err(|e| read_err(path, format!("not a readable JPEG: {e:?}")))?;
        if let Some(info) = dec.info() {
            check_image_size(path, info.width as u64, info.height as u64)?;
        }
        let pixels = dec
            .decode()
            .map_err(|e| read_err(path, format!("not a readable JPEG: {e:?}")))?;
        let info = dec
            .info()
            .ok_or_else(|| read_err(path, "JPEG without a header"))?;
        let (w, h) = (info.width as u32, info.height as u32);
        let channels = pixels.len() / (w as usize * h as usize).max(1);
        return Ok((
            w,
            h,
            to_rgb(&pixels, channels)
                .ok_or_else(|| read_err(path, format!("{channels} colour channels")))?,
        ));
    }
    let (w, h, channels, depth16, data) = decode_png(path, &bytes)?;
    if depth16 {
        return Err(read_err(
            path,
            "a 16-bit image: give an 8-bit colour image as --color (16-bit PNGs are depth)",
        ));
    }
    Ok((
        w,
        h,
        to_rgb(&data, channels)
            .ok_or_else(|| read_err(path, format!("{channels} colour channels")))?,
    ))
}

fn to_rgb(data: &[u8], channels: usize) -> Option<Vec<u8>> {
    match channels {
        1 => Some(data.iter().flat_map(|&g| [g, g, g]).collect()),
        3 => Some(data.to_vec()),
        4 => Some(
            data.chunks_exact(4)
                .flat_map(|c| [c[0], c[1], c[2]])
                .collect(),
        ),
        _ => None,
    }
}

/// (width, height, channels, 16-bit?, samples as bytes: big-endian pairs when 16-bit).
/// The largest image the importer decodes (8192 x 8192): its size is read from the header and
/// checked before any pixel buffer is allocated, so a header claiming terabytes is an error
/// (found by the `rgbd` fuzz target), and a frame stays within about 1.5 GiB of buffers.
pub const MAX_IMAGE_PIXELS: u64 = 8192 * 8192;

fn check_image_size(path: &Path, width: u64, height: u64) -> Result<(), CaptureError> {
    if width.saturating_mul(height) > MAX_IMAGE_PIXELS {
        return Err(read_err(
            path,
            format!("the image is {width}x{height} pixels; the importer reads at most 8192x8192 (downscale it first)"),
        ));
    }
    Ok(())
}

fn decode_png(path: &Path, bytes: &[u8]) -> Result<(u32, u32, usize, bool, Vec<u8>), CaptureError> {
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec
        .read_info()
        .map_err(|e| read_err(path, format!("not a readable PNG: {e}")))?;
    let (w, h) = (reader.info().width, reader.info().height);
    check_image_size(path, w as u64, h as u64)?;
    let mut buf = vec![0; reader.output_buffer_size().unwrap_or(0)];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| read_err(path, format!("truncated or corrupt PNG: {e}")))?;
    buf.truncate(info.buffer_size());
    let channels = info.color_type.samples();
    Ok((
        info.width,
        info.height,
        channels,
        info.bit_depth == png::BitDepth::Sixteen,
        buf,
    ))
}

/// Reads depth in metres: a 16-bit PNG (value × `depth_scale` metres; 0 = invalid) or a `.npy`
/// of float32/float64 metres (NaN or 0 = invalid) or uint16 (× `depth_scale`).
pub fn read_depth(path: &Path, depth_scale: f32) -> Result<(u32, u32, Vec<f32>), CaptureError> {
    let bytes = std::fs::read(path).map_err(|e| read_err(path, e))?;
    decode_depth(path, &bytes, depth_scale)
}

/// [`read_depth`] of bytes already read (`path` only names them in errors).
pub fn decode_depth(
    path: &Path,
    bytes: &[u8],
    depth_scale: f32,
) -> Result<(u32, u32, Vec<f32>), CaptureError> {
    let valid = |m: f32| {
        if m.is_finite() && m > 0.0 {
            m
        } else {
            f32::NAN
        }
    };
    if bytes.starts_with(b"\x93NUMPY") {
        return read_npy(path, &bytes, depth_scale, valid);
    }
    let (w, h, channels, depth16, data) = decode_png(path, &bytes)?;
    if !depth16 || channels != 1 {
        return Err(read_err(path, "depth must be a single-channel 16-bit PNG (mm with the default --depth-scale 0.001) or a float .npy in metres"));
    }
    let m = data
        .chunks_exact(2)
        .map(|c| {
            let v = u16::from_be_bytes([c[0], c[1]]);
            valid(v as f32 * depth_scale)
        })
        .collect();
    Ok((w, h, m))
}

fn read_npy(
    path: &Path,
    bytes: &[u8],
    depth_scale: f32,
    valid: impl Fn(f32) -> f32,
) -> Result<(u32, u32, Vec<f32>), CaptureError> {
    let bad = |d: &str| read_err(path, format!("not a usable .npy depth array: {d}"));
    if bytes.len() < 10 {
        return Err(bad("truncated header"));
    }
    let (header_len, start) = if bytes[6] == 1 {
        (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
    } else {
        if bytes.len() < 12 {
            return Err(bad("truncated header"));
        }
        (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )
    };
    let header = std::str::from_utf8(
        bytes
            .get(start..start + header_len)
            .ok_or_else(|| bad("truncated header"))?,
    )
    .map_err(|_| bad("header is not text"))?;
    if header.contains("'fortran_order': True") {
        return Err(bad("Fortran order; save it C-contiguous"));
    }
    let descr = header
        .split("'descr':")
        .nth(1)
        .and_then(|s| s.split('\'').nth(1))
        .ok_or_else(|| bad("no dtype"))?;
    let shape: Vec<usize> = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split('(').nth(1))
        .and_then(|s| s.split(')').next())
        .map(|s| s.split(',').filter_map(|d| d.trim().parse().ok()).collect())
        .ok_or_else(|| bad("no shape"))?;
    let [h, w] = shape[..] else {
        return Err(bad(&format!("shape {shape:?}, expected (height, width)")));
    };
    let data = &bytes[start + header_len..];
    check_image_size(path, w as u64, h as u64)?;
    let n = w * h;
    let vals: Vec<f32> = match descr {
        "<f4" if data.len() >= n * 4 => data
            .chunks_exact(4)
            .take(n)
            .map(|c| valid(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        "<f8" if data.len() >= n * 8 => data
            .chunks_exact(8)
            .take(n)
            .map(|c| valid(f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32))
            .collect(),
        "<u2" if data.len() >= n * 2 => data
            .chunks_exact(2)
            .take(n)
            .map(|c| valid(u16::from_le_bytes([c[0], c[1]]) as f32 * depth_scale))
            .collect(),
        "<f4" | "<f8" | "<u2" => return Err(bad("truncated data")),
        other => {
            return Err(bad(&format!(
                "dtype {other}; use float32/float64 metres or uint16"
            )))
        }
    };
    Ok((w as u32, h as u32, vals))
}

/// Reads intrinsics: JSON (`{"width", "height", "fx", "fy", "cx", "cy", "distortion_model",
/// "distortion": [k1, k2, p1, p2, k3, k4, k5, k6]}`, also ROS-style `"K"`/`"D"` arrays) or a ROS
/// `camera_info` YAML (`image_width`, `image_height`, `camera_matrix.data`,
/// `distortion_model`, `distortion_coefficients.data`). Coefficients are in OpenCV order.
pub fn read_intrinsics(path: &Path) -> Result<CameraModel, CaptureError> {
    let text = std::fs::read_to_string(path).map_err(|e| read_err(path, e))?;
    parse_intrinsics(path, &text)
}

/// [`read_intrinsics`] of text already read (`path` only names it in errors).
pub fn parse_intrinsics(path: &Path, text: &str) -> Result<CameraModel, CaptureError> {
    let bad = |d: String| CaptureError::Intrinsics {
        path: path.display().to_string(),
        detail: d,
    };
    let (w, h, k, model, d): (f64, f64, Vec<f64>, String, Vec<f64>) =
        if text.trim_start().starts_with('{') {
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
            let num = |key: &str| v.get(key).and_then(|x| x.as_f64());
            let arr = |key: &str| {
                v.get(key)
                    .and_then(|x| x.as_array())
                    .map(|a| a.iter().filter_map(|x| x.as_f64()).collect::<Vec<_>>())
            };
            let k = match (num("fx"), num("fy"), num("cx"), num("cy")) {
                (Some(fx), Some(fy), Some(cx), Some(cy)) => {
                    vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
                }
                _ => arr("K")
                    .or_else(|| arr("k"))
                    .ok_or_else(|| bad("needs fx, fy, cx, cy (or a 9-element K)".into()))?,
            };
            (
                num("width").ok_or_else(|| bad("needs width".into()))?,
                num("height").ok_or_else(|| bad("needs height".into()))?,
                k,
                v.get("distortion_model")
                    .and_then(|x| x.as_str())
                    .unwrap_or("plumb_bob")
                    .to_string(),
                arr("distortion")
                    .or_else(|| arr("D"))
                    .or_else(|| arr("d"))
                    .unwrap_or_default(),
            )
        } else {
            let scalar = |key: &str| -> Option<String> {
                text.lines().find_map(|l| {
                    l.trim()
                        .strip_prefix(key)
                        .and_then(|r| r.trim().strip_prefix(':'))
                        .map(|r| r.trim().trim_matches('"').to_string())
                })
            };
            let data = |block: &str| -> Option<Vec<f64>> {
                let at = text.find(&format!("{block}:"))?;
                let rest = &text[at..];
                let open = rest.find("data:")? + 5;
                let inner = rest[open..].split('[').nth(1)?.split(']').next()?;
                Some(
                    inner
                        .split(',')
                        .filter_map(|x| x.trim().parse().ok())
                        .collect(),
                )
            };
            (
                scalar("image_width")
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| bad("needs image_width".into()))?,
                scalar("image_height")
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| bad("needs image_height".into()))?,
                data("camera_matrix").ok_or_else(|| bad("needs camera_matrix.data".into()))?,
                scalar("distortion_model").unwrap_or_else(|| "plumb_bob".into()),
                data("distortion_coefficients").unwrap_or_default(),
            )
        };
    if k.len() != 9 {
        return Err(bad(format!(
            "camera matrix has {} values, expected 9",
            k.len()
        )));
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    if !(fx > 0.0 && fy > 0.0 && w >= 1.0 && h >= 1.0)
        || [fx, fy, cx, cy].iter().any(|v| !v.is_finite())
    {
        return Err(bad(format!(
            "focal lengths must be positive and the size at least 1x1 (fx {fx}, fy {fy}, {w}x{h})"
        )));
    }
    let dist = Distortion::from_coefficients(&model, &d).map_err(|e| bad(e.to_string()))?;
    Ok(CameraModel {
        intrinsics: Intrinsics {
            width: w as u32,
            height: h as u32,
            fx: fx as f32,
            fy: fy as f32,
            cx: cx as f32,
            cy: cy as f32,
        },
        distortion: dist,
    })
}

/// Resamples a distorted image onto the ideal pinhole of the same intrinsics (nearest pixel,
/// so depth edges are not blended). `channels` values per pixel.
pub fn undistort<T: Copy>(cam: &CameraModel, data: &[T], channels: usize, fill: T) -> Vec<T> {
    let k = &cam.intrinsics;
    if cam.distortion.is_none() {
        return data.to_vec();
    }
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = vec![fill; w * h * channels];
    for v in 0..h {
        for u in 0..w {
            // Pixel centres, as everywhere in the crate.
            let x = ((u as f64 + 0.5) - k.cx as f64) / k.fx as f64;
            let y = ((v as f64 + 0.5) - k.cy as f64) / k.fy as f64;
            let (xd, yd) = cam.distortion.distort(x, y);
            let (su, sv) = (
                xd * k.fx as f64 + k.cx as f64,
                yd * k.fy as f64 + k.cy as f64,
            );
            if su >= 0.0 && sv >= 0.0 && (su as usize) < w && (sv as usize) < h {
                let (src, dst) = (
                    ((sv as usize) * w + su as usize) * channels,
                    (v * w + u) * channels,
                );
                out[dst..dst + channels].copy_from_slice(&data[src..src + channels]);
            }
        }
    }
    out
}

/// Temporal fusion of registered depth frames of a still camera: per pixel, the median of the
/// valid (finite, > 0) values, or NaN where fewer than a third of the frames saw it (a surface
/// seen once among many misses is more likely a flying pixel than a surface). Sensor noise
/// drops by about the square root of the frame count and holes of single frames fill.
pub fn fuse_depth(frames: &[Vec<f32>]) -> Vec<f32> {
    let Some(first) = frames.first() else {
        return Vec::new();
    };
    if frames.len() == 1 {
        return first.clone();
    }
    let need = frames.len().div_ceil(3);
    let mut values = Vec::with_capacity(frames.len());
    (0..first.len())
        .map(|i| {
            values.clear();
            values.extend(
                frames
                    .iter()
                    .filter_map(|f| f.get(i).copied())
                    .filter(|d| d.is_finite() && *d > 0.0),
            );
            if values.len() < need {
                return f32::NAN;
            }
            values.sort_by(f32::total_cmp);
            let n = values.len();
            if n % 2 == 1 {
                values[n / 2]
            } else {
                0.5 * (values[n / 2 - 1] + values[n / 2])
            }
        })
        .collect()
}

/// Checks a frame before import: depth registered to colour (same size), intrinsics of that
/// size, and some valid depth.
pub fn check_frame(
    cam: &CameraModel,
    (cw, ch): (u32, u32),
    (dw, dh): (u32, u32),
    depth_m: &[f32],
) -> Result<(), CaptureError> {
    if (cw, ch) != (dw, dh) {
        return Err(CaptureError::SizeMismatch {
            color_w: cw,
            color_h: ch,
            depth_w: dw,
            depth_h: dh,
        });
    }
    let k = cam.intrinsics;
    if (k.width, k.height) != (cw, ch) {
        return Err(CaptureError::IntrinsicsSize {
            iw: k.width,
            ih: k.height,
            w: cw,
            h: ch,
        });
    }
    if !depth_m.iter().any(|d| d.is_finite()) {
        return Err(CaptureError::EmptyDepth);
    }
    Ok(())
}

/// Reads an instance mask (8- or 16-bit single-channel PNG of ids, 0 = none) and optional labels
/// (JSON object: id -> label, as a segmenter writes them).
pub fn read_masks(
    mask: &Path,
    labels: Option<&Path>,
) -> Result<(u32, u32, ExternalMasks), CaptureError> {
    let bytes = std::fs::read(mask).map_err(|e| read_err(mask, e))?;
    let labels = match labels {
        Some(l) => Some((l, std::fs::read_to_string(l).map_err(|e| read_err(l, e))?)),
        None => None,
    };
    decode_masks(mask, &bytes, labels.as_ref().map(|(l, t)| (*l, t.as_str())))
}

/// [`read_masks`] of bytes and labels text already read (the paths only name them in errors).
pub fn decode_masks(
    mask: &Path,
    bytes: &[u8],
    labels: Option<(&Path, &str)>,
) -> Result<(u32, u32, ExternalMasks), CaptureError> {
    let (w, h, channels, sixteen, data) = decode_png(mask, bytes)?;
    if channels != 1 {
        return Err(read_err(
            mask,
            "an instance mask must be a single-channel PNG of ids",
        ));
    }
    let ids = if sixteen {
        data.chunks_exact(2)
            .map(|c| u16::from_be_bytes([c[0], c[1]]))
            .collect()
    } else {
        data.iter().map(|&v| v as u16).collect()
    };
    let mut out = ExternalMasks {
        ids,
        labels: Default::default(),
    };
    if let Some((l, text)) = labels {
        let map: std::collections::BTreeMap<String, String> =
            serde_json::from_str(text).map_err(|e| {
                read_err(
                    l,
                    format!("labels must be a JSON object of id -> label: {e}"),
                )
            })?;
        for (id, label) in map {
            let id: u16 = id
                .parse()
                .map_err(|_| read_err(l, format!("'{id}' is not an instance id")))?;
            out.labels.insert(id, label);
        }
    }
    Ok((w, h, out))
}
