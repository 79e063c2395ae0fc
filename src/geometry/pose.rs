//! Poses, and the 9-D pose vector the model uses: translation plus the first two columns of
//! the rotation matrix. Gram-Schmidt turns any two (non-parallel) vectors back into a rotation.
//! `training/` has the Python twin of these functions, tested against the same vectors.

use glamx::{Mat3, Pose3, Quat, Vec3};
use serde::{Deserialize, Serialize};

/// Why a 9-D vector is not a pose.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum Pose9Error {
    #[error("pose vector holds a non-finite value (NaN or infinity)")]
    NonFinite,
    #[error("the two rotation vectors are (nearly) parallel or zero, so they span no rotation")]
    Degenerate,
}

/// Gram-Schmidt: the rotation whose first column is `a` normalised and whose second column is
/// `b` with its `a` component removed, normalised; the third is their cross product.
pub fn gram_schmidt(a: Vec3, b: Vec3) -> Result<Mat3, Pose9Error> {
    if !(a.is_finite() && b.is_finite()) {
        return Err(Pose9Error::NonFinite);
    }
    let a_len = a.length();
    if a_len < 1e-6 {
        return Err(Pose9Error::Degenerate);
    }
    let c0 = a / a_len;
    let b_perp = b - c0 * c0.dot(b);
    let b_len = b_perp.length();
    // Relative threshold: parallel inputs leave only rounding noise in b_perp.
    if b_len < 1e-6 * b.length().max(1e-6) || b_len < 1e-9 {
        return Err(Pose9Error::Degenerate);
    }
    let c1 = b_perp / b_len;
    Ok(Mat3::from_cols(c0, c1, c0.cross(c1)))
}

/// `[tx, ty, tz, r00, r10, r20, r01, r11, r21]`: translation, then the first two columns.
pub fn pose9_from_pose(pose: &Pose3) -> [f32; 9] {
    let m = Mat3::from_quat(pose.rotation);
    let (t, c0, c1) = (pose.translation, m.x_axis, m.y_axis);
    [t.x, t.y, t.z, c0.x, c0.y, c0.z, c1.x, c1.y, c1.z]
}

/// Inverse of [`pose9_from_pose`] for any 9-D vector whose rotation part is not degenerate.
pub fn pose_from_pose9(v: &[f32; 9]) -> Result<Pose3, Pose9Error> {
    if v.iter().any(|x| !x.is_finite()) {
        return Err(Pose9Error::NonFinite);
    }
    let r = gram_schmidt(Vec3::new(v[3], v[4], v[5]), Vec3::new(v[6], v[7], v[8]))?;
    Ok(Pose3::from_parts(
        Vec3::new(v[0], v[1], v[2]),
        Quat::from_mat3(&r).normalize(),
    ))
}

/// A pose with yaw `yaw_rad` about the world z axis, at `translation`.
pub fn yaw_pose(translation: Vec3, yaw_rad: f32) -> Pose3 {
    Pose3::from_parts(translation, Quat::from_rotation_z(yaw_rad))
}

/// The angle (radians) by which `rotation` tips the z axis away from the vertical: 0 for a
/// turn about z alone, pi for upside down.
pub fn tilt_rad(rotation: &Quat) -> f32 {
    (*rotation * Vec3::Z).z.clamp(-1.0, 1.0).acos()
}

/// How a pose is written in scene files: translation in metres and a unit quaternion (x, y, z, w),
/// the order ROS and Rerun use.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    pub translation_m: [f32; 3],
    pub rotation_xyzw: [f32; 4],
}

pub fn pose_to_xyzw(pose: &Pose3) -> PoseJson {
    let t = pose.translation;
    let q = pose.rotation;
    PoseJson {
        translation_m: [t.x, t.y, t.z],
        rotation_xyzw: [q.x, q.y, q.z, q.w],
    }
}

/// Reads a pose back; the quaternion is normalised, and a zero or non-finite one is an error.
pub fn pose_from_xyzw(p: &PoseJson) -> Result<Pose3, Pose9Error> {
    let t = Vec3::from_array(p.translation_m);
    let [x, y, z, w] = p.rotation_xyzw;
    let q = Quat::from_xyzw(x, y, z, w);
    if !t.is_finite() || !q.is_finite() {
        return Err(Pose9Error::NonFinite);
    }
    if q.length() < 1e-6 {
        return Err(Pose9Error::Degenerate);
    }
    Ok(Pose3::from_parts(t, q.normalize()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3) -> bool {
        (a - b).length() < 1e-5
    }

    #[test]
    fn tilt_is_the_angle_the_z_axis_is_tipped_by() {
        let yaw = Quat::from_rotation_z(0.9);
        assert!(tilt_rad(&yaw) < 1e-3);
        assert!((tilt_rad(&(yaw * Quat::from_rotation_x(1.3))) - 1.3).abs() < 1e-5);
        let flipped = Quat::from_rotation_y(std::f32::consts::PI);
        assert!((tilt_rad(&flipped) - std::f32::consts::PI).abs() < 1e-3);
    }

    #[test]
    fn pose9_round_trips_a_rotated_pose() {
        let pose = Pose3::from_parts(
            Vec3::new(0.1, -0.2, 0.3),
            Quat::from_euler(glamx::EulerRot::ZYX, 0.7, -0.3, 1.2),
        );
        let back = pose_from_pose9(&pose9_from_pose(&pose)).unwrap();
        assert!(close(back.translation, pose.translation));
        assert!(back.rotation.angle_between(pose.rotation) < 1e-4);
    }

    #[test]
    fn gram_schmidt_orthonormalises_skewed_vectors() {
        // Same vectors as training/tests/test_pose.py, so Rust and Python agree.
        let r = gram_schmidt(Vec3::new(2.0, 0.0, 0.0), Vec3::new(1.0, 3.0, 0.0)).unwrap();
        assert!(close(r.x_axis, Vec3::X));
        assert!(close(r.y_axis, Vec3::Y));
        assert!(close(r.z_axis, Vec3::Z));
        let r = gram_schmidt(Vec3::new(1.0, 1.0, 0.0), Vec3::new(0.0, 0.0, 5.0)).unwrap();
        let s = std::f32::consts::FRAC_1_SQRT_2;
        assert!(close(r.x_axis, Vec3::new(s, s, 0.0)));
        assert!(close(r.y_axis, Vec3::Z));
        assert!(close(r.z_axis, Vec3::new(s, -s, 0.0)));
        assert!((r.determinant() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn gram_schmidt_rejects_parallel_zero_and_nan() {
        assert_eq!(
            gram_schmidt(Vec3::X, Vec3::X * 3.0),
            Err(Pose9Error::Degenerate)
        );
        assert_eq!(
            gram_schmidt(Vec3::ZERO, Vec3::Y),
            Err(Pose9Error::Degenerate)
        );
        assert_eq!(
            pose_from_pose9(&[0.0, 0.0, f32::NAN, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]),
            Err(Pose9Error::NonFinite)
        );
    }

    #[test]
    fn json_pose_rejects_zero_quaternion() {
        let p = PoseJson {
            translation_m: [0.0; 3],
            rotation_xyzw: [0.0; 4],
        };
        assert_eq!(pose_from_xyzw(&p), Err(Pose9Error::Degenerate));
    }
}
