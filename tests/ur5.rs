//! UR5 kinematics: FK(IK(pose)) = pose, unreachable poses reported as such.

use ff3d::nbv::ur5::{forward, forward_chain, inverse, nearest_solution, JointLimits, HOME};
use nalgebra::{Isometry3, Vector3};
use rand::{Rng, SeedableRng};

fn random_joints(rng: &mut rand::rngs::StdRng) -> [f64; 6] {
    let mut q = [0.0; 6];
    for (j, v) in q.iter_mut().enumerate() {
        let lim = if j == 2 { 3.0 } else { 3.1 };
        *v = rng.random_range(-lim..lim);
    }
    q
}

#[test]
fn fk_of_ik_reproduces_random_reachable_poses() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let limits = JointLimits::default();
    let mut total_solutions = 0;
    for _ in 0..500 {
        let q = random_joints(&mut rng);
        let target = forward(&q);
        let sols = inverse(&target, &q, &limits);
        assert!(!sols.is_empty(), "pose from joints {q:?} reported unreachable");
        total_solutions += sols.len();
        for s in &sols {
            let got = forward(s);
            assert!((got.translation.vector - target.translation.vector).norm() < 1e-9);
            assert!(got.rotation.angle_to(&target.rotation) < 1e-9);
            for j in 0..6 {
                assert!(s[j] >= limits.lower[j] - 1e-12 && s[j] <= limits.upper[j] + 1e-12);
            }
        }
        // The nearest solution to the joints that made the pose is those joints.
        let best = nearest_solution(&target, &q, &limits).unwrap();
        let d: f64 = best.iter().zip(&q).map(|(a, b)| (a - b).abs()).sum();
        assert!(d < 1e-6, "nearest {best:?} vs {q:?}");
    }
    assert!(total_solutions > 500 * 4, "the closed form finds the usual several solutions ({total_solutions})");
}

#[test]
fn unreachable_poses_are_reported_unreachable() {
    let limits = JointLimits::default();
    for p in [Vector3::new(1.2, 0.0, 0.3), Vector3::new(0.0, 0.0, 1.2), Vector3::new(0.7, 0.7, 0.5)] {
        let target = Isometry3::translation(p.x, p.y, p.z);
        assert!(inverse(&target, &HOME, &limits).is_empty(), "{p:?} is beyond the UR5's reach");
    }
    // Inside the shoulder cylinder: the wrist centre is nearer the base axis than d4.
    let near_axis = Isometry3::translation(0.0, 0.02, 0.4);
    for s in inverse(&near_axis, &HOME, &limits) {
        assert!((forward(&s).translation.vector - near_axis.translation.vector).norm() < 1e-9);
    }
}

#[test]
fn forward_chain_ends_at_tool0() {
    let q = HOME;
    let chain = forward_chain(&q);
    assert!((chain[5].translation.vector - forward(&q).translation.vector).norm() < 1e-12);
    // Zero pose of the UR5 (standard DH): tool0 at x = a2 + a3, y = -(d4 + d6)... z = d1 - d5.
    let zero = forward(&[0.0; 6]);
    let t = zero.translation.vector;
    assert!((t.x - (-0.425 - 0.39225)).abs() < 1e-12 && (t.y - -(0.10915 + 0.0823)).abs() < 1e-12 && (t.z - (0.089159 - 0.09465)).abs() < 1e-12, "{t:?}");
}
