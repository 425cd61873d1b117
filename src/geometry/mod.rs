//! Poses and frames: conversions between geometry_msgs and nalgebra, and a static
//! transform tree (what `/tf_static` carries).

pub mod boxes;
mod tf;
pub use tf::{frame_name, StaticTfTree, TfError};

use nalgebra::{Isometry3, Quaternion as NQuat, Translation3, UnitQuaternion, Vector3 as NVec3};

use crate::msgs::{Point, Pose, Quaternion, Transform, Vector3};

/// A rigid transform; `T_a_b` maps coordinates in frame b to frame a.
pub type Iso = Isometry3<f64>;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseError {
    #[error("pose has a non-finite value")]
    NonFinite,
    #[error("quaternion ({x}, {y}, {z}, {w}) has norm {norm:.6}, too far from 1 to be a rotation")]
    NotUnit { x: f64, y: f64, z: f64, w: f64, norm: f64 },
}

/// Quaternions whose squared norm is within this of 1 are normalised silently; others are
/// rejected (a zero or garbage quaternion is a bug upstream, not a rotation). tf2's own bound
/// (`QUATERNION_NORMALIZATION_TOLERANCE` in its BufferCore), so a hand-rounded `/tf_static`
/// that tf2 and RViz take, `[0.71, 0, 0, 0.71]` say, is taken here too.
pub const QUATERNION_NORM_SQUARED_TOLERANCE: f64 = 0.01;

pub fn quaternion_to_nalgebra(q: &Quaternion) -> Result<UnitQuaternion<f64>, PoseError> {
    unit_quaternion([q.x, q.y, q.z, q.w])
}

/// `[x, y, z, w]` as a rotation, normalised, if it is one within tf2's tolerance.
pub fn unit_quaternion(v: [f64; 4]) -> Result<UnitQuaternion<f64>, PoseError> {
    if !v.iter().all(|c| c.is_finite()) {
        return Err(PoseError::NonFinite);
    }
    let norm_squared = v.iter().map(|c| c * c).sum::<f64>();
    if (norm_squared - 1.0).abs() >= QUATERNION_NORM_SQUARED_TOLERANCE {
        return Err(PoseError::NotUnit { x: v[0], y: v[1], z: v[2], w: v[3], norm: norm_squared.sqrt() });
    }
    Ok(UnitQuaternion::from_quaternion(NQuat::new(v[3], v[0], v[1], v[2])))
}

pub fn quaternion_from_nalgebra(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn check_finite(v: [f64; 3]) -> Result<NVec3<f64>, PoseError> {
    if v.iter().all(|c| c.is_finite()) { Ok(NVec3::from(v)) } else { Err(PoseError::NonFinite) }
}

pub fn pose_to_iso(p: &Pose) -> Result<Iso, PoseError> {
    let t = check_finite([p.position.x, p.position.y, p.position.z])?;
    Ok(Iso::from_parts(Translation3::from(t), quaternion_to_nalgebra(&p.orientation)?))
}

pub fn iso_to_pose(t: &Iso) -> Pose {
    let v = t.translation.vector;
    Pose { position: Point { x: v.x, y: v.y, z: v.z }, orientation: quaternion_from_nalgebra(&t.rotation) }
}

pub fn transform_to_iso(t: &Transform) -> Result<Iso, PoseError> {
    let v = check_finite([t.translation.x, t.translation.y, t.translation.z])?;
    Ok(Iso::from_parts(Translation3::from(v), quaternion_to_nalgebra(&t.rotation)?))
}

pub fn iso_to_transform(t: &Iso) -> Transform {
    let v = t.translation.vector;
    Transform { translation: Vector3 { x: v.x, y: v.y, z: v.z }, rotation: quaternion_from_nalgebra(&t.rotation) }
}

/// An isometry from a translation `[x, y, z]` and a quaternion `[x, y, z, w]`.
pub fn iso_from_parts(translation: [f64; 3], quaternion_xyzw: [f64; 4]) -> Result<Iso, PoseError> {
    let [x, y, z, w] = quaternion_xyzw;
    Ok(Iso::from_parts(Translation3::from(check_finite(translation)?), quaternion_to_nalgebra(&Quaternion { x, y, z, w })?))
}

/// The camera pose at `eye` looking at `target` (optical frame: z forward, x right, y down;
/// the image's horizon stays level).
pub fn look_at(eye: nalgebra::Point3<f64>, target: nalgebra::Point3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let x = z.cross(&NVec3::z()).try_normalize(1e-9).unwrap_or(NVec3::x());
    let y = z.cross(&x);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(Translation3::from(eye.coords), UnitQuaternion::from_rotation_matrix(&r))
}

