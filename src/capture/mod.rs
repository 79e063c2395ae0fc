//! Captured RGB-D frames into scenes: no meshes, no ground-truth poses, no masks.
//!
//! [`import`] reads a colour image (PNG or JPEG), a depth image (16-bit PNG in depth units, or a
//! float `.npy` in metres) and pinhole intrinsics with lens distortion (JSON, or a ROS
//! `CameraInfo` YAML: `plumb_bob` / `rational_polynomial`, i.e. OpenCV's `k1..k6, p1, p2`). The
//! depth is assumed **registered to the colour camera** (same size, same intrinsics: what
//! RealSense `aligned_depth_to_color` and Azure Kinect `depth_to_rgb` publish); other sizes are
//! rejected. Both images are undistorted to the ideal pinhole, then [`crate::capture::segmentation`]
//! finds the table plane (which defines the world frame) and clusters the points above it into
//! objects. Each object gets a colour name, a size, a rough shape class, and a collision shape
//! fitted to its partial view by [`crate::cloud::fit`] (a box or a cylinder where the
//! footprint says so, else the hull completed behind; always on a flat base on the table;
//! static obstacles extruded down to the table). The result is an ordinary [`Scene`]: the pipeline, physics and recording run on it as
//! on simulated ones, and it is written as the usual ROS 2 MCAP scene file.

/// ROS 2 bags (MCAP) to scenes: topics, frames, depth fusion.
pub mod bag;
/// Table plane, workspace and clusters of a captured frame.
pub mod segmentation;

use crate::geometry::{Pose3, Vec3};
use crate::scene::{Camera, Images, Intrinsics, Scene, SceneObject, Table};
use segmentation::ShapeClass;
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

#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {detail}")]
    Read { path: String, detail: String },
    #[error("intrinsics {path}: {detail}")]
    Intrinsics { path: String, detail: String },
    #[error("the colour image is {color_w}x{color_h} but the depth image is {depth_w}x{depth_h}: sport-viz expects depth registered to the colour camera (e.g. RealSense aligned_depth_to_color); register it first")]
    SizeMismatch {
        color_w: u32,
        color_h: u32,
        depth_w: u32,
        depth_h: u32,
    },
    #[error("the intrinsics are for {iw}x{ih} images but the images are {w}x{h}")]
    IntrinsicsSize { iw: u32, ih: u32, w: u32, h: u32 },
    #[error("the depth image has no valid pixel (all 0 or NaN): nothing to import")]
    EmptyDepth,
    #[error("segmentation: {0}")]
    Segment(#[from] segmentation::SegmentError),
    #[error("no object found above the table (clusters need {min} points)", min = segmentation::MIN_CLUSTER_POINTS)]
    NoObjects,
}

fn read_err(path: &Path, detail: impl std::fmt::Display) -> CaptureError {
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

/// Why a cluster was kept or dropped (the recording shows it).
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterVerdict {
    pub centroid_world_m: Vec3,
    pub points: usize,
    /// The cluster's points in the world (table) frame.
    pub points_world_m: Vec<Vec3>,
    /// Became a scene object (movable, or a static obstacle when `fixed`).
    pub kept: bool,
    /// Kept as a static obstacle (never moved, never the object to move).
    pub fixed: bool,
    pub reason: String,
}

/// Limits of what counts as a movable tabletop object in a captured frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectLimits {
    /// Clusters whose largest extent is below this are noise (a speck, a cable end).
    pub min_size_m: f32,
    /// Footprints wider than this are furniture, walls or devices, not objects to move.
    pub max_footprint_m: f32,
    pub max_height_m: f32,
    /// An object rests on the table: its lowest seen point is at most this high (objects in
    /// front hide the base of those behind them, so not much less).
    pub max_base_height_m: f32,
    /// Pixels this close to the image border mean the cluster is only partly in view.
    pub border_px: u32,
}

impl Default for ObjectLimits {
    fn default() -> Self {
        ObjectLimits {
            min_size_m: 0.015,
            max_footprint_m: 0.45,
            max_height_m: 0.45,
            max_base_height_m: 0.05,
            border_px: 2,
        }
    }
}

/// What the import found.
#[derive(Debug, Clone)]
pub struct CaptureReport {
    /// A sample of the table plane's inlier points, world frame (for the recording).
    pub plane_points_world_m: Vec<Vec3>,
    pub plane_inliers: usize,
    pub valid_pixels: usize,
    /// Depth pixels removed as flying pixels before clustering.
    pub flying_pixels_removed: usize,
    /// Area of the table surface actually seen (the workspace), m².
    pub workspace_area_m2: f32,
    pub clusters: Vec<ClusterVerdict>,
}

/// Nouns a user may call a cluster of this rough shape ("the blue cube", "the tall bottle").
fn shape_synonyms(c: ShapeClass) -> &'static [&'static str] {
    match c {
        ShapeClass::Flat => &["plate", "tray", "book", "lid"],
        ShapeClass::Tall => &["bottle", "can", "cylinder", "carton"],
        ShapeClass::Compact => &["box", "cube", "block", "package"],
    }
}

fn shape_word(c: ShapeClass) -> &'static str {
    match c {
        ShapeClass::Flat => "flat object",
        ShapeClass::Tall => "tall object",
        ShapeClass::Compact => "object",
    }
}

/// Instance masks from an external segmenter (LISA, Grounded-SAM, ...): per-pixel ids (0 =
/// none) and, where it named them, a label per id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExternalMasks {
    pub ids: Vec<u16>,
    pub labels: std::collections::BTreeMap<u16, String>,
}

/// Builds a scene from an undistorted, registered RGB-D frame (no ground truth used).
pub fn scene_from_frame(
    name: &str,
    k: Intrinsics,
    rgb: Vec<u8>,
    depth_m: Vec<f32>,
    seed: u64,
) -> Result<(Scene, CaptureReport), CaptureError> {
    scene_from_frame_with_masks(name, k, rgb, depth_m, None, seed)
}

/// As [`scene_from_frame`]; with `masks`, objects are the masks' instances (points above the
/// table only) with their labels instead of the geometric clusters.
pub fn scene_from_frame_with_masks(
    name: &str,
    k: Intrinsics,
    rgb: Vec<u8>,
    depth_m: Vec<f32>,
    masks: Option<&ExternalMasks>,
    seed: u64,
) -> Result<(Scene, CaptureReport), CaptureError> {
    let mut depth_m = depth_m;
    let flying_pixels_removed = segmentation::remove_flying_pixels(&k, &mut depth_m);
    let pts = segmentation::camera_points_with_pixels(&k, &depth_m)?;
    if pts.is_empty() {
        return Err(CaptureError::EmptyDepth);
    }
    let cam_pts: Vec<Vec3> = pts.iter().map(|p| p.0).collect();
    let table = TableView::find(&cam_pts, seed)?;
    let pieces = split_touching(segments(&pts, &table.plane, &k, masks), &rgb, &table.plane);
    let limits = ObjectLimits::default();
    let mut mask = vec![0u16; depth_m.len()];
    let mut objects = Vec::new();
    let mut verdicts = Vec::new();
    for piece in &pieces {
        let id = objects.len() as u16 + 1;
        let (verdict, object) = judge_piece(piece, id, &table, &k, &rgb, &limits);
        verdicts.push(verdict);
        if let Some((object, pixels)) = object {
            for px in pixels {
                mask[px] = id;
            }
            objects.push(object);
        }
    }
    if !objects.iter().any(|o| !o.fixed) {
        return Err(CaptureError::NoObjects);
    }
    let [width_m, depth_of_table_m] = table.size_m();
    let scene = Scene {
        name: name.to_string(),
        seed: None,
        table: Table {
            size_m: [width_m, depth_of_table_m],
            color_rgb: [200, 200, 200],
        },
        camera: Camera {
            intrinsics: k,
            world_from_camera: table.world_from_camera,
        },
        objects,
        instructions: vec![],
        images: Some(Images {
            width: k.width,
            height: k.height,
            color_rgb: rgb,
            depth_m,
            instance_mask: Some(mask),
        }),
    };
    let to_world = Pose3::from_translation(-table.centre);
    let step = (table.inliers.len() / 4000).max(1);
    let report = CaptureReport {
        plane_points_world_m: table
            .inliers
            .iter()
            .step_by(step)
            .map(|p| to_world * *p)
            .collect(),
        plane_inliers: table.plane.inliers,
        valid_pixels: pts.len(),
        flying_pixels_removed,
        workspace_area_m2: table.workspace.area_m2(),
        clusters: verdicts,
    };
    Ok((scene, report))
}

/// The table a frame shows: its plane, the part of it actually seen (not the infinite plane),
/// and the world frame, centred on that part so the table rectangle is centred at the origin.
struct TableView {
    plane: segmentation::Plane,
    world_from_camera: Pose3,
    workspace: segmentation::Workspace,
    /// The workspace's centre in the plane's own frame (the world origin).
    centre: Vec3,
    /// The plane's inliers in the plane's own frame.
    inliers: Vec<Vec3>,
}

impl TableView {
    fn find(cam_pts: &[Vec3], seed: u64) -> Result<TableView, CaptureError> {
        let plane = segmentation::fit_plane(cam_pts, seed)?;
        let table_from_camera = segmentation::camera_from_table(&plane).inverse();
        let inliers: Vec<Vec3> = cam_pts
            .iter()
            .filter(|p| plane.height(**p).abs() < segmentation::PLANE_INLIER_M)
            .map(|p| table_from_camera * *p)
            .collect();
        let inliers_xy: Vec<[f32; 2]> = inliers.iter().map(|p| [p.x, p.y]).collect();
        let workspace =
            segmentation::Workspace::from_inliers(&inliers_xy).ok_or(CaptureError::NoObjects)?;
        let (lo, hi) = workspace.bounds_m();
        let centre = Vec3::new((lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5, 0.0);
        Ok(TableView {
            plane,
            world_from_camera: Pose3::from_translation(-centre) * table_from_camera,
            workspace,
            centre,
            inliers,
        })
    }

    /// The seen table's extents (x, y), metres.
    fn size_m(&self) -> [f32; 2] {
        let (lo, hi) = self.workspace.bounds_m();
        let half = [(hi[0] - lo[0]) * 0.5, (hi[1] - lo[1]) * 0.5];
        [half[0] * 2.0, half[1] * 2.0]
    }

    /// Whether a world point stands over the seen table (within `margin` grid cells).
    fn over_workspace(&self, p: Vec3, margin: i64) -> bool {
        self.workspace
            .contains(p.x + self.centre.x, p.y + self.centre.y, margin)
    }
}

/// The frame's segments with the segmenter's label: the external masks' ids when given, else
/// the geometric clusters above the table.
fn segments(
    pts: &[(Vec3, usize)],
    plane: &segmentation::Plane,
    k: &Intrinsics,
    masks: Option<&ExternalMasks>,
) -> Vec<(segmentation::Cluster, Option<String>)> {
    let Some(m) = masks else {
        return segmentation::cluster_above_with_pixels(pts, plane, Some(k.fx.min(k.fy)))
            .into_iter()
            .map(|c| (c, None))
            .collect();
    };
    let mut groups: std::collections::BTreeMap<u16, (Vec<Vec3>, Vec<usize>)> = Default::default();
    for (p, px) in pts {
        let id = m.ids.get(*px).copied().unwrap_or(0);
        if id != 0 && plane.height(*p) > segmentation::ABOVE_TABLE_M {
            let g = groups.entry(id).or_default();
            g.0.push(*p);
            g.1.push(*px);
        }
    }
    groups
        .into_iter()
        .filter(|(_, (p, _))| p.len() >= segmentation::MIN_CLUSTER_POINTS)
        .map(|(id, (points, pixels))| {
            (
                segmentation::Cluster::new(points, pixels),
                m.labels.get(&id).cloned(),
            )
        })
        .collect()
}

/// A segment to judge as an object: its cluster, the segmenter's label, and a note when it was
/// split from a larger cluster.
struct Piece {
    cluster: segmentation::Cluster,
    label: Option<String>,
    split_note: Option<String>,
}

/// Touching objects (two colours side by side, or a waist or height valley in one colour's
/// footprint): one piece each, with a note for the Capture verdict. Labelled masks stay whole.
fn split_touching(
    segments: Vec<(segmentation::Cluster, Option<String>)>,
    rgb: &[u8],
    plane: &segmentation::Plane,
) -> Vec<Piece> {
    let mut pieces = Vec::new();
    for (c, label) in segments {
        let split = label.is_none().then(|| {
            segmentation::split_by_colour(&c, rgb, plane.normal)
                .map(|(a, b, [wa, wb])| (a, b, format!("{wa} and {wb} side by side")))
                .or_else(|| {
                    segmentation::split_by_shape(&c, plane)
                        .map(|(a, b, why)| (a, b, why.to_string()))
                })
        });
        match split.flatten() {
            Some((a, b, why)) => {
                let note = format!("split from one cluster: {why}");
                for cluster in [a, b] {
                    pieces.push(Piece {
                        cluster,
                        label: None,
                        split_note: Some(note.clone()),
                    });
                }
            }
            None => pieces.push(Piece {
                cluster: c,
                label,
                split_note: None,
            }),
        }
    }
    pieces
}

/// Width, depth and height above the table of world points' bounding box.
fn extents(pts: &[Vec3]) -> [f32; 3] {
    let bb = crate::geometry::Aabb::from_points(pts.iter().copied());
    bb.map(|b| [b.size().x, b.size().y, b.max.z.max(0.0)])
        .unwrap_or([0.0; 3])
}

/// Drops the outliers of an object-sized cloud (stray depth, flying pixels that survived):
/// statistical outliers, then the outer 0.5% per side along each table axis (depth noise
/// spreads a face by a few sigma; the hull would take its extreme point).
fn trim_outliers(world: &mut Vec<Vec3>, pixels: &mut Vec<usize>) {
    let mut keep = segmentation::statistical_inliers(world, 8, 2.0);
    let kept: Vec<Vec3> = keep.iter().map(|&i| world[i]).collect();
    let bounds: Vec<(f32, f32)> = (0..3)
        .map(|a| {
            let v: Vec<f32> = kept.iter().map(|p| p[a]).collect();
            (percentile(v.clone(), 0.005), percentile(v, 0.995))
        })
        .collect();
    keep.retain(|&i| {
        let p = world[i];
        (0..2).all(|a| (bounds[a].0..=bounds[a].1).contains(&p[a])) && p.z <= bounds[2].1
    });
    if keep.len() < world.len() && keep.len() >= segmentation::MIN_CLUSTER_POINTS {
        *world = keep.iter().map(|&i| world[i]).collect();
        if !pixels.is_empty() {
            *pixels = keep.iter().map(|&i| pixels[i]).collect();
        }
    }
}

/// Why a piece is a static obstacle rather than an object to move, if it is.
fn why_static(
    base_z_m: f32,
    on_border: bool,
    large: bool,
    size_cm: &str,
    limits: &ObjectLimits,
) -> Option<String> {
    // Written as "not resting" so a NaN base counts as not resting.
    if !(base_z_m <= limits.max_base_height_m) {
        Some(format!(
            "does not rest on the table (lowest point {:.0} cm above it)",
            base_z_m * 100.0
        ))
    } else if on_border {
        Some("touches the image border: only partly in view".to_string())
    } else if large {
        Some(format!("larger than a tabletop object ({size_cm})"))
    } else {
        None
    }
}

/// What a kept piece is called: the segmenter's label, else its shape's word; obstacles are
/// "obstacle".
fn object_label(piece: &Piece, fixed: bool, desc: &segmentation::ClusterDescription) -> String {
    if fixed {
        "obstacle".to_string()
    } else {
        piece
            .label
            .clone()
            .unwrap_or_else(|| shape_word(desc.shape).to_string())
    }
}

/// The words an instruction may name a kept piece by. Obstacles are named only as obstacles,
/// so "the white object" never grounds to a wall; a segmenter's label names the object, and
/// shape nouns beside it would make it ambiguous.
fn object_synonyms(
    piece: &Piece,
    fixed: bool,
    desc: &segmentation::ClusterDescription,
    label: &str,
) -> Vec<String> {
    if fixed {
        return vec!["background".to_string()];
    }
    (if piece.label.is_some() {
        &[][..]
    } else {
        shape_synonyms(desc.shape)
    })
    .iter()
    .map(|w| w.to_string())
    .chain(["thing".to_string(), "item".to_string(), label.to_string()])
    .collect()
}

/// The Capture document's line for a kept piece: colour, label, fitted size and kind, its id,
/// and why it is a static obstacle when it is one.
fn kept_reason(
    desc: &segmentation::ClusterDescription,
    label: &str,
    fitted: &crate::cloud::fit::Fitted,
    id: u16,
    why_static: Option<&str>,
) -> String {
    let size = fitted.size_m;
    format!(
        "{} {} ({:.1}x{:.1}x{:.1} cm, {}) as object {id}{}",
        desc.color_name,
        label,
        size[0] * 100.0,
        size[1] * 100.0,
        size[2] * 100.0,
        fitted.kind.as_str(),
        why_static
            .map(|why| format!(", a static obstacle: {why}"))
            .unwrap_or_default()
    )
}

/// Judges one piece: the verdict for the report, and (when kept) the scene object with id `id`
/// and its pixels for the instance mask.
fn judge_piece(
    piece: &Piece,
    id: u16,
    table: &TableView,
    k: &Intrinsics,
    rgb: &[u8],
    limits: &ObjectLimits,
) -> (ClusterVerdict, Option<(SceneObject, Vec<usize>)>) {
    let c = &piece.cluster;
    let world_from_camera = table.world_from_camera;
    let mut world: Vec<Vec3> = c.points.iter().map(|p| world_from_camera * *p).collect();
    let mut pixels = c.pixels.clone();
    let mut verdict = ClusterVerdict {
        centroid_world_m: mean(&world),
        points: world.len(),
        points_world_m: world.clone(),
        kept: false,
        fixed: false,
        reason: String::new(),
    };
    let size = extents(&world);
    if size[0].max(size[1]).max(size[2]) < limits.min_size_m {
        verdict.reason = format!(
            "smaller than {:.1} cm: noise, not an object",
            limits.min_size_m * 100.0
        );
        return (verdict, None);
    }
    let large = size[0].max(size[1]) > limits.max_footprint_m || size[2] > limits.max_height_m;
    if !large {
        trim_outliers(&mut world, &mut pixels);
    }
    let size = extents(&world);
    let base_z = percentile(world.iter().map(|p| p.z).collect(), 0.02);
    let base: Vec<Vec3> = world
        .iter()
        .copied()
        .filter(|p| p.z <= base_z + 0.01)
        .collect();
    let base_over =
        base.iter().filter(|p| table.over_workspace(**p, 2)).count() * 2 >= base.len().max(1);
    let on_border = pixels.iter().any(|&px| {
        let (u, v) = (px as u32 % k.width, px as u32 / k.width);
        u < limits.border_px
            || v < limits.border_px
            || u + limits.border_px >= k.width
            || v + limits.border_px >= k.height
    });
    let size_cm = format!(
        "{:.0}x{:.0}x{:.0} cm",
        size[0] * 100.0,
        size[1] * 100.0,
        size[2] * 100.0
    );
    if !base_over {
        verdict.reason = format!("not over the table's seen surface: background ({size_cm})");
        return (verdict, None);
    }
    let fixed_because = why_static(base_z, on_border, large, &size_cm, limits);
    let fixed = fixed_because.is_some();
    if fixed {
        // Only what stands over the table matters to placements there.
        let keep: Vec<usize> = (0..world.len())
            .filter(|&i| table.over_workspace(world[i], 1))
            .collect();
        if keep.len() < segmentation::MIN_CLUSTER_POINTS {
            verdict.reason = format!(
                "{}, and too little of it over the table to matter",
                fixed_because.unwrap_or_default()
            );
            return (verdict, None);
        }
        world = keep.iter().map(|&i| world[i]).collect();
        if !pixels.is_empty() {
            pixels = keep.iter().map(|&i| pixels[i]).collect();
        }
        // Big clouds: a stride sample is enough for a hull.
        let stride = (world.len() / 20_000).max(1);
        world = world.into_iter().step_by(stride).collect();
    }
    verdict.centroid_world_m = mean(&world);
    verdict.points = world.len();
    verdict.points_world_m = world.clone();
    let camera_from_world = world_from_camera.inverse();
    let segment = segmentation::Cluster::new(
        world.iter().map(|p| camera_from_world * *p).collect(),
        pixels.clone(),
    );
    let desc = segmentation::describe(&segment, &table.plane, rgb);
    // The collision shape the settle judges with (`cloud::fit`: base on the table, boxes and
    // cylinders fitted as such, the unseen back completed; obstacles down to the table).
    let fitted = if fixed {
        crate::cloud::fit::fit_obstacle(&world, world_from_camera.translation)
    } else {
        crate::cloud::fit::fit_resting(&world, world_from_camera.translation)
    };
    let Some((fitted, mesh)) = fitted.and_then(|f| f.shape.to_mesh().ok().map(|mesh| (f, mesh)))
    else {
        verdict.reason = "too thin for a collision shape".into();
        return (verdict, None);
    };
    let label = object_label(piece, fixed, &desc);
    verdict.kept = true;
    verdict.fixed = fixed;
    verdict.reason = kept_reason(&desc, &label, &fitted, id, fixed_because.as_deref());
    if let Some(note) = &piece.split_note {
        verdict.reason.push_str(&format!(" ({note})"));
    }
    let synonyms = object_synonyms(piece, fixed, &desc, &label);
    let object = SceneObject {
        id,
        asset_id: format!("captured/cluster-{id}"),
        label: label.rsplit(' ').next().unwrap_or("object").to_string(),
        category: if fixed { "obstacle" } else { "object" }.into(),
        synonyms,
        color_name: desc.color_name.to_string(),
        color_rgb: mean_rgb(rgb, &pixels),
        shape: fitted.shape,
        mesh,
        world_from_object: fitted.world_from_object,
        fixed,
    };
    (verdict, Some((object, pixels)))
}

fn mean(points: &[Vec3]) -> Vec3 {
    points.iter().copied().sum::<Vec3>() / points.len().max(1) as f32
}

/// The `q` quantile (0..1) of `values` (0 when empty).
fn percentile(mut values: Vec<f32>, q: f32) -> f32 {
    crate::cloud::fit::quantile(&mut values, q)
}

fn mean_rgb(rgb: &[u8], pixels: &[usize]) -> [u8; 3] {
    let mut s = [0u64; 3];
    for &p in pixels {
        for c in 0..3 {
            s[c] += rgb.get(p * 3 + c).copied().unwrap_or(0) as u64;
        }
    }
    let n = pixels.len().max(1) as u64;
    [(s[0] / n) as u8, (s[1] / n) as u8, (s[2] / n) as u8]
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

/// Reads the three files, checks them against each other, undistorts, segments.
pub fn import(
    color: &Path,
    depth: &Path,
    intrinsics: &Path,
    depth_scale: f32,
    name: &str,
) -> Result<(Scene, CaptureReport), CaptureError> {
    import_with_masks(color, depth, intrinsics, depth_scale, None, name)
}

/// As [`import`], with an external mask (and labels) replacing the geometric clustering.
pub fn import_with_masks(
    color: &Path,
    depth: &Path,
    intrinsics: &Path,
    depth_scale: f32,
    masks: Option<(&Path, Option<&Path>)>,
    name: &str,
) -> Result<(Scene, CaptureReport), CaptureError> {
    let cam = read_intrinsics(intrinsics)?;
    let (cw, ch, rgb) = read_color(color)?;
    let (dw, dh, depth_m) = read_depth(depth, depth_scale)?;
    check_frame(&cam, (cw, ch), (dw, dh), &depth_m)?;
    let masks = match masks {
        None => None,
        Some((m, labels)) => {
            let (mw, mh, mut masks) = read_masks(m, labels)?;
            if (mw, mh) != (cw, ch) {
                return Err(read_err(
                    m,
                    format!("the mask is {mw}x{mh}, the images {cw}x{ch}"),
                ));
            }
            masks.ids = undistort(&cam, &masks.ids, 1, 0u16);
            Some(masks)
        }
    };
    let rgb = undistort(&cam, &rgb, 3, 0u8);
    let depth_m = undistort(&cam, &depth_m, 1, f32::NAN);
    scene_from_frame_with_masks(name, cam.intrinsics, rgb, depth_m, masks.as_ref(), 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A still camera's noisy sequence of one depth image: Kinect-like noise and 5% holes per
    /// frame. Fusing 9 frames must cut the noise by more than half and the holes to almost none.
    #[test]
    fn fusing_frames_of_a_noisy_sequence_cuts_noise_and_holes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let truth: Vec<f32> = (0..4000).map(|i| 0.6 + (i % 80) as f32 * 0.01).collect();
        let frame = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
            truth
                .iter()
                .map(|&z| {
                    if rng.random::<f32>() < 0.05 {
                        f32::NAN
                    } else {
                        z + crate::scene::depth_noise_m(z) * crate::util::standard_normal(rng)
                    }
                })
                .collect()
        };
        let frames: Vec<Vec<f32>> = (0..9).map(|_| frame(&mut rng)).collect();
        let stats = |d: &[f32]| {
            let errs: Vec<f32> = d
                .iter()
                .zip(&truth)
                .filter(|(a, _)| a.is_finite())
                .map(|(a, b)| a - b)
                .collect();
            let rms = (errs.iter().map(|e| e * e).sum::<f32>() / errs.len() as f32).sqrt();
            let holes = d.iter().filter(|x| !x.is_finite()).count() as f32 / d.len() as f32;
            (rms, holes)
        };
        let (rms1, holes1) = stats(&frames[0]);
        let (rms9, holes9) = stats(&fuse_depth(&frames));
        eprintln!("1 frame: rms {rms1:.4} m, holes {holes1:.3}; 9 fused: rms {rms9:.4} m, holes {holes9:.4}");
        assert!(rms9 < 0.5 * rms1, "rms {rms1} -> {rms9}");
        assert!(
            holes9 < 0.005 && holes1 > 0.03,
            "holes {holes1} -> {holes9}"
        );
        let bits = |d: &[f32]| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fuse_depth(&frames[..1])), bits(&frames[0]));
    }
}
