//! UR5 kinematics with its standard DH parameters: forward kinematics of `tool0`, and the
//! closed-form inverse (up to 8 solutions, Hawkins 2013), each verified by FK before it is
//! returned, so an unreachable pose is reported as unreachable, never as a wrong solution.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion};

pub const D1: f64 = 0.089159;
pub const A2: f64 = -0.425;
pub const A3: f64 = -0.39225;
pub const D4: f64 = 0.10915;
pub const D5: f64 = 0.09465;
pub const D6: f64 = 0.0823;

const D: [f64; 6] = [D1, 0.0, 0.0, D4, D5, D6];
const A: [f64; 6] = [0.0, A2, A3, 0.0, 0.0, 0.0];
const ALPHA: [f64; 6] = [PI / 2.0, 0.0, 0.0, PI / 2.0, -PI / 2.0, 0.0];

pub type Joints = [f64; 6];

/// Joint limits (rad); the UR5's defaults, with the elbow kept to ±π as ur_description does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub lower: Joints,
    pub upper: Joints,
}

impl Default for JointLimits {
    fn default() -> Self {
        let t = 2.0 * PI;
        JointLimits { lower: [-t, -t, -PI, -t, -t, -t], upper: [t, t, PI, t, t, t] }
    }
}

/// A solution is accepted when FK reproduces the pose to within these.
const POSITION_TOLERANCE: f64 = 1e-9;
const ROTATION_TOLERANCE: f64 = 1e-9;

fn dh(i: usize, theta: f64) -> Matrix4<f64> {
    let (st, ct) = theta.sin_cos();
    let (sa, ca) = ALPHA[i].sin_cos();
    Matrix4::new(
        ct, -st * ca, st * sa, A[i] * ct,
        st, ct * ca, -ct * sa, A[i] * st,
        0.0, sa, ca, D[i],
        0.0, 0.0, 0.0, 1.0,
    )
}

fn to_iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), UnitQuaternion::from_rotation_matrix(&r))
}

/// The frames of all six joints' outputs (`T_base_i`, i = 1..6); the last is `tool0`.
pub fn forward_chain(q: &Joints) -> [Isometry3<f64>; 6] {
    let mut m = Matrix4::identity();
    let mut out = [Isometry3::identity(); 6];
    for i in 0..6 {
        m *= dh(i, q[i]);
        out[i] = to_iso(&m);
    }
    out
}

/// `T_base_tool0`.
pub fn forward(q: &Joints) -> Isometry3<f64> {
    let mut m = Matrix4::identity();
    for i in 0..6 {
        m *= dh(i, q[i]);
    }
    to_iso(&m)
}

fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation))
}

fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a < -PI {
        a += 2.0 * PI;
    }
    a
}

/// Every closed-form candidate, angles in (-π, π]; unverified.
fn candidates(target: &Isometry3<f64>, q6_when_singular: f64) -> Vec<Joints> {
    let t = target.to_homogeneous();
    let mut out = Vec::new();
    // Wrist centre (origin of frame 5) and theta1.
    let p05 = t * nalgebra::Vector4::new(0.0, 0.0, -D6, 1.0);
    let r = p05.x.hypot(p05.y);
    if r < D4.abs() {
        return out;
    }
    let psi = p05.y.atan2(p05.x);
    let phi = (D4 / r).clamp(-1.0, 1.0).acos();
    let t_inv = t.try_inverse().unwrap_or_else(Matrix4::identity);
    for q1 in [psi + phi + PI / 2.0, psi - phi + PI / 2.0] {
        let (s1, c1) = q1.sin_cos();
        let c5 = (t[(0, 3)] * s1 - t[(1, 3)] * c1 - D4) / D6;
        if c5.abs() > 1.0 + 1e-12 {
            continue;
        }
        let q5a = c5.clamp(-1.0, 1.0).acos();
        for q5 in [q5a, -q5a] {
            let s5 = q5.sin();
            let q6 = if s5.abs() < 1e-10 {
                q6_when_singular
            } else {
                // X and Y axes of the base frame seen from frame 6.
                let (xx, xy) = (t_inv[(0, 0)], t_inv[(1, 0)]);
                let (yx, yy) = (t_inv[(0, 1)], t_inv[(1, 1)]);
                ((-xy * s1 + yy * c1) / s5).atan2((xx * s1 - yx * c1) / s5)
            };
            // Remaining chain: T14 = T01^-1 T06 T56^-1 T45^-1.
            let t01 = dh(0, q1);
            let t45 = dh(4, q5);
            let t56 = dh(5, q6);
            let (Some(i01), Some(i45), Some(i56)) = (t01.try_inverse(), t45.try_inverse(), t56.try_inverse()) else { continue };
            let t14 = i01 * t * i56 * i45;
            // Origin of frame 3 in frame 1: joints 2 and 3 turn about z1, so the chain is the
            // planar 2R arm x = a2 c2 + a3 c23, y = a2 s2 + a3 s23.
            let p13 = t14 * nalgebra::Vector4::new(0.0, -D4, 0.0, 1.0);
            let (px, py) = (p13.x, p13.y);
            let c3 = (px * px + py * py - A2 * A2 - A3 * A3) / (2.0 * A2 * A3);
            if c3.abs() > 1.0 + 1e-12 {
                continue;
            }
            let q3a = c3.clamp(-1.0, 1.0).acos();
            for q3 in [q3a, -q3a] {
                let q2 = py.atan2(px) - (A3 * q3.sin()).atan2(A2 + A3 * q3.cos());
                let t12 = dh(1, q2);
                let t23 = dh(2, q3);
                let (Some(i12), Some(i23)) = (t12.try_inverse(), t23.try_inverse()) else { continue };
                let t34 = i23 * i12 * t14;
                let q4 = t34[(1, 0)].atan2(t34[(0, 0)]);
                out.push([wrap(q1), wrap(q2), wrap(q3), wrap(q4), wrap(q5), wrap(q6)]);
            }
        }
    }
    out
}

/// All inverse-kinematics solutions of `T_base_tool0` within `limits`, each joint taken as
/// the 2π-equivalent nearest to `current`, sorted by distance from `current`. Each solution
/// reproduces the pose by FK within 1e-9 m and 1e-9 rad; an empty result means unreachable.
pub fn inverse(target: &Isometry3<f64>, current: &Joints, limits: &JointLimits) -> Vec<Joints> {
    let mut solutions: Vec<Joints> = Vec::new();
    for mut q in candidates(target, current[5]) {
        let (dp, dr) = pose_error(&forward(&q), target);
        if !(dp <= POSITION_TOLERANCE && dr <= ROTATION_TOLERANCE) {
            continue;
        }
        let mut ok = true;
        for j in 0..6 {
            // The representative of q[j] + 2πk nearest the current joint, if within limits.
            let k = ((current[j] - q[j]) / (2.0 * PI)).round();
            let mut best = None;
            for dk in [-1.0, 0.0, 1.0] {
                let v = q[j] + 2.0 * PI * (k + dk);
                if v >= limits.lower[j] - 1e-12 && v <= limits.upper[j] + 1e-12 {
                    let better = best.is_none_or(|b: f64| (v - current[j]).abs() < (b - current[j]).abs());
                    if better {
                        best = Some(v);
                    }
                }
            }
            match best {
                Some(v) => q[j] = v,
                None => {
                    ok = false;
                    break;
                }
            }
        }
        if ok && !solutions.iter().any(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9)) {
            solutions.push(q);
        }
    }
    let dist = |q: &Joints| q.iter().zip(current).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
    solutions.sort_by(|a, b| dist(a).total_cmp(&dist(b)));
    solutions
}

/// The solution nearest `current`, or `None` when the pose is unreachable.
pub fn nearest_solution(target: &Isometry3<f64>, current: &Joints, limits: &JointLimits) -> Option<Joints> {
    inverse(target, current, limits).into_iter().next()
}

/// A comfortable pose with the tool pointing forward (+x of the base), used as the start.
pub const HOME: Joints = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0];
