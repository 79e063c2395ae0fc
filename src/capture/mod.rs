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
/// A frame to a scene: plane, segments, objects with fitted shapes.
mod frame;
/// The readers: colour, depth, intrinsics, masks; undistortion, depth fusion.
mod rgbd;
/// Table plane, workspace and clusters of a captured frame.
pub mod segmentation;

pub use frame::*;
pub use rgbd::*;

use crate::scene::Scene;
use rgbd::read_err;
use std::path::Path;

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
