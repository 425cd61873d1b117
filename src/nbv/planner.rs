//! Next-best view (paper 4.3.3, Algorithm 1): fruits still occluded from every view so far form
//! the under-observed set; IG(V) = Σ over them of (1 − I(v)) (or Beer–Lambert visibility);
//! the camera position is moved by gradient ascent on IG, each step a small conic program
//! (clarabel): maximise ∇IGᵀx inside a trust region, the UR5's reach, a stand-off from every
//! obstacle and fruit, and height bounds. The camera always looks at the under-observed
//! fruits' centroid. Multi-start from a view sphere; the best pose the UR5 IK accepts wins.
//! Optionally (`frame_edge`) each target's gain is weighted by how far inside the frame it is.

use super::frame::{FieldOfView, FrameTerm};
use super::occlusion::{FruitTarget, OcclusionField, VisibilityModel};
use super::ur5::{self, JointLimits, Joints};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{Isometry3, Point3, Vector3};

#[derive(Debug, Clone, PartialEq)]
pub struct NbvParams {
    pub model: VisibilityModel,
    /// A fruit leaves the under-observed set once some view saw it with an un-normalised
    /// occlusion (Σ∫g, m) below this. Un-normalised so it does not drift as the map grows.
    pub occlusion_threshold_m: f64,
    /// A fruit whose returns gave a trusted sphere fit ([`PlannerFruit::sphere_fit`]) leaves the
    /// under-observed set too: its centre and size are measured already. Not in the paper, and
    /// level with the occlusion test alone in the trials, so off by default.
    pub skip_fitted: bool,
    /// The current view's clear line counts as having seen a fruit only when the fruit lies
    /// in its image (`Robot::fov`; in front of the camera when there is none).
    pub current_view_in_frame: bool,
    /// Gradient-ascent iterations per start (Algorithm 1's iteration threshold).
    pub iterations: u32,
    /// Starts sampled on the view sphere (plus the current camera position).
    pub starts: u32,
    /// Radius of the view sphere around the targets (m).
    pub view_distance_m: f64,
    /// Initial and smallest trust-region radius (m).
    pub trust_region_m: f64,
    pub min_step_m: f64,
    /// Camera distance from the shoulder joint (0, 0, d1): at least / at most (m).
    pub reach_min_m: f64,
    pub reach_max_m: f64,
    /// Camera distance from every obstacle Gaussian's mean and every fruit centre, at least (m).
    pub standoff_m: f64,
    /// Camera distance from the targets' centroid, at least (m): keeps the view wide enough
    /// to cover the canopy and near the range the detector was trained at.
    pub min_target_distance_m: f64,
    /// Camera height in base_link (m).
    pub height_min_m: f64,
    pub height_max_m: f64,
    /// Gaussians farther than this many standard deviations from a ray are culled.
    pub cull_sigma: f64,
    /// With the camera's field of view known ([`Robot::fov`]), each target's gain counts only
    /// as far as the target is inside the frame: halved at this edge ratio
    /// ([`FieldOfView::edge_ratio`], 1 = on the edge; see [`FrameTerm`]). None: the paper's
    /// gain, blind to the frame.
    pub frame_edge: Option<f64>,
    /// How much a target's gain depends on seeing it from a new direction (0..1, not in the
    /// paper): its gain is weighted by 1 − w + w Π_k (1 − cos θ_k)/2, θ_k the angle at the
    /// fruit between the candidate camera and the k-th earlier view that detected it
    /// ([`PlannerFruit::seen_from`]). Leaves pressed against a fruit hide it over a cone of
    /// directions that the obstacle Gaussians (built from the views taken) barely show; 0: the
    /// paper's gain.
    pub view_novelty: f64,
}

impl Default for NbvParams {
    fn default() -> Self {
        crate::params::Params::default().nbv.to_nbv().expect("default nbv parameters are valid")
    }
}

/// What the planner needs to know about the robot.
#[derive(Debug, Clone)]
pub struct Robot {
    /// The camera optical frame in tool0.
    pub t_tool0_camera: Isometry3<f64>,
    pub limits: JointLimits,
    /// The camera's field of view, when known (the frame term and `targets_outside_frame`).
    pub fov: Option<FieldOfView>,
}

/// A fruit of the map with its history: `seen_occlusion_m` is the smallest un-normalised
/// occlusion of any view that observed it (∞ if none measured yet).
#[derive(Debug, Clone, PartialEq)]
pub struct PlannerFruit {
    pub id: u32,
    pub target: FruitTarget,
    pub seen_occlusion_m: f64,
    /// The map's centre and diameter of it come from a trusted sphere fit to its returns
    /// (`refine.*`): some view saw it whole enough.
    pub sphere_fit: bool,
    /// Camera positions (base_link) of the distinct views that detected it, for
    /// [`NbvParams::view_novelty`]; empty: none known.
    pub seen_from: Vec<Vector3<f64>>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum NbvStatus {
    /// An optimised pose that passed the IK.
    Optimised,
    /// Nothing is under-observed; the pose keeps every fruit in view but gains nothing.
    NothingToObserve,
    /// No start gave a pose the IK accepts: the current pose is returned.
    FallbackCurrent,
}

#[derive(Debug, Clone)]
pub struct NbvResult {
    pub status: NbvStatus,
    pub camera_pose: Isometry3<f64>,
    pub joints: Joints,
    pub reachable: bool,
    /// IG at the current and at the returned pose, weighted as the plan weighed it (frame
    /// term, novelty).
    pub ig_before: f64,
    pub ig_after: f64,
    /// Indices (into the input fruits) of the under-observed set.
    pub under_observed: Vec<usize>,
    /// The fruits the view was planned for (`occlusion_before` / `_after` are theirs): the
    /// under-observed set, or every fruit when it is empty (`NothingToObserve`).
    pub targets: Vec<usize>,
    pub occlusion_before: Vec<f64>,
    pub occlusion_after: Vec<f64>,
    pub iterations: u32,
    /// Conic steps rejected: clarabel's status was not Solved/AlmostSolved, or its solution was
    /// not finite or broke a constraint beyond the tolerance (each halves the trust region).
    pub solver_failures: u32,
    pub starts: u32,
    /// Targets whose centre lies outside the image at the returned pose (None: the field of
    /// view is not known).
    pub targets_outside_frame: Option<usize>,
}

/// The frame term of a plan: the camera looks at `look_at` from wherever it goes.
#[derive(Debug, Clone, Copy)]
pub struct Framing {
    pub term: FrameTerm,
    pub look_at: Vector3<f64>,
}

/// The novelty term of a plan ([`NbvParams::view_novelty`]): its weight, and per target (in
/// the order of the targets) the camera positions of the earlier views that detected it.
#[derive(Debug, Clone)]
pub struct Novelty {
    pub weight: f64,
    pub seen_from: Vec<Vec<Vector3<f64>>>,
}

/// A target's novelty weight 1 − w + w Π_k (1 − cos θ_k)/2 at camera position `p` and its
/// gradient; θ_k is the angle at `centre` between `p` and `seen_from[k]` (views at the centre
/// itself have no direction and are skipped). A camera at the centre has no direction either:
/// weight 1. Every earlier view multiplies the weight down, so a fruit seen from many
/// directions has little left to gain from any.
pub fn novelty_weight(p: &Vector3<f64>, centre: &Vector3<f64>, seen_from: &[Vector3<f64>], weight: f64) -> (f64, Vector3<f64>) {
    let v = p - centre;
    let len = v.norm();
    if len < 1e-9 || weight == 0.0 {
        return (1.0, Vector3::zeros());
    }
    let u = v / len;
    // Product rule one factor at a time: (Π f)' = (Π f)' f_k + (Π f) f_k'. With ∂u/∂p =
    // (I − uuᵀ)/L, ∂[(1 − u·d)/2]/∂p = −(d − u (u·d)) / 2L.
    let (mut product, mut d_product) = (1.0, Vector3::zeros());
    for d in seen_from.iter().filter_map(|s| (s - centre).try_normalize(1e-9)) {
        let (f, df) = ((1.0 - u.dot(&d)) / 2.0, -(d - u * u.dot(&d)) / (2.0 * len));
        d_product = d_product * f + df * product;
        product *= f;
    }
    (1.0 - weight + weight * product, d_product * weight)
}

/// IG at camera position `p` over `targets` and its gradient; with `framing`, each target's
/// gain weighted by how far inside the frame it is; with `novelty`, by how new the direction
/// it is seen from is.
pub fn information_gain(field: &OcclusionField, model: &VisibilityModel, targets: &[FruitTarget], p: &Vector3<f64>, framing: Option<&Framing>, novelty: Option<&Novelty>) -> (f64, Vector3<f64>) {
    let n = field.len();
    let mut ig = 0.0;
    let mut grad = Vector3::zeros();
    debug_assert!(novelty.is_none_or(|nv| nv.seen_from.len() == targets.len()), "one list of views per target");
    for (i, t) in targets.iter().enumerate() {
        let (raw, g) = field.raw_occlusion_grad(p, t);
        let (gain, d) = model.gain(raw, n);
        let (w, dw) = framing.map_or((1.0, Vector3::zeros()), |f| f.term.weight_grad(p, &f.look_at, &t.center));
        let (nv, dnv) = novelty.and_then(|nv| nv.seen_from.get(i).map(|s| novelty_weight(p, &t.center, s, nv.weight))).unwrap_or((1.0, Vector3::zeros()));
        ig += w * nv * gain;
        grad += g * (d * w * nv) + dw * (gain * nv) + dnv * (gain * w);
    }
    (ig, grad)
}

/// How many of `targets` have their centre outside the image of a camera at `pose`.
pub fn outside_frame(fov: &FieldOfView, pose: &Isometry3<f64>, targets: &[FruitTarget]) -> usize {
    targets.iter().filter(|t| !fov.contains(&(pose.inverse() * Point3::from(t.center)).coords)).count()
}

/// The constraints every returned camera position satisfies (checked exactly).
pub struct Constraints<'a> {
    pub params: &'a NbvParams,
    /// Points the camera keeps away from, each with its distance: obstacle means and fruit
    /// centres (`standoff_m`), the targets' centroid (`min_target_distance_m`).
    pub keep_away: Vec<(Vector3<f64>, f64)>,
}

impl<'a> Constraints<'a> {
    /// Stand-off from every obstacle mean and fruit centre, and the minimum target distance.
    pub fn new(params: &'a NbvParams, field: &OcclusionField, fruits: &[FruitTarget], centroid: Option<Vector3<f64>>) -> Self {
        let mut keep_away: Vec<(Vector3<f64>, f64)> = field.gaussians.iter().map(|g| (g.mean, params.standoff_m)).collect();
        keep_away.extend(fruits.iter().map(|f| (f.center, params.standoff_m)));
        keep_away.extend(centroid.map(|c| (c, params.min_target_distance_m)));
        Constraints { params, keep_away }
    }
}

pub fn shoulder() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, ur5::D1)
}

impl Constraints<'_> {
    pub fn violation(&self, p: &Vector3<f64>) -> Option<String> {
        let q = self.params;
        // Every comparison below is false for a NaN: say so rather than pass it.
        if !p.iter().all(|v| v.is_finite()) {
            return Some(format!("position ({}, {}, {}) is not finite", p.x, p.y, p.z));
        }
        let r = (p - shoulder()).norm();
        if r > q.reach_max_m + 1e-7 {
            return Some(format!("{r:.3} m from the shoulder, above reach_max_m {}", q.reach_max_m));
        }
        if r < q.reach_min_m - 1e-7 {
            return Some(format!("{r:.3} m from the shoulder, below reach_min_m {}", q.reach_min_m));
        }
        if p.z < q.height_min_m - 1e-7 || p.z > q.height_max_m + 1e-7 {
            return Some(format!("height {:.3} m outside [{}, {}]", p.z, q.height_min_m, q.height_max_m));
        }
        for (c, min) in &self.keep_away {
            let d = (p - c).norm();
            if d < min - 1e-7 {
                return Some(format!("{d:.3} m from the point ({:.3}, {:.3}, {:.3}), which the camera keeps {min} m away from", c.x, c.y, c.z));
            }
        }
        None
    }

    /// One trust-region step from `p` along `grad` as a conic program:
    ///   min −gᵀx  s.t.  ‖x − p‖ ≤ ρ,  ‖x − shoulder‖ ≤ R,  ûᵀ(x − shoulder) ≥ r_min,
    ///   z_min ≤ x_z ≤ z_max,  nⱼᵀ(x − cⱼ) ≥ dⱼ  for every keep-away point cⱼ within dⱼ + ρ.
    /// The two non-convex constraints (minimum reach, stand-off) are replaced by their
    /// tangent half-spaces at p, which lie inside the true feasible set, so a solution of the
    /// program is feasible for the real constraints too.
    pub fn step(&self, p: &Vector3<f64>, grad: &Vector3<f64>, rho: f64) -> Result<Vector3<f64>, String> {
        let q = self.params;
        let sh = shoulder();
        let mut rows: Vec<([f64; 3], f64)> = Vec::new(); // a·x ≤ b
        let u = (p - sh).try_normalize(1e-9).unwrap_or(Vector3::x());
        rows.push(([-u.x, -u.y, -u.z], -q.reach_min_m - u.dot(&sh)));
        rows.push(([0.0, 0.0, 1.0], q.height_max_m));
        rows.push(([0.0, 0.0, -1.0], -q.height_min_m));
        for (c, min) in &self.keep_away {
            let v = p - c;
            let dist = v.norm();
            if dist < min + rho + 1e-9 && dist > 1e-9 {
                let n = v / dist;
                rows.push(([-n.x, -n.y, -n.z], -min - n.dot(c)));
            }
        }
        let m_lin = rows.len();
        // A x + s = b with s in [Nonnegative(m_lin), SOC(4) trust region, SOC(4) reach].
        let mut a = vec![vec![0.0; 3]; m_lin + 8];
        let mut b = vec![0.0; m_lin + 8];
        for (i, (row, rhs)) in rows.iter().enumerate() {
            a[i].copy_from_slice(row);
            b[i] = *rhs;
        }
        let soc = |a: &mut Vec<Vec<f64>>, b: &mut Vec<f64>, at: usize, centre: &Vector3<f64>, radius: f64| {
            b[at] = radius;
            for k in 0..3 {
                a[at + 1 + k][k] = -1.0;
                b[at + 1 + k] = -centre[k];
            }
        };
        soc(&mut a, &mut b, m_lin, p, rho);
        soc(&mut a, &mut b, m_lin + 4, &sh, q.reach_max_m);
        let a_csc = dense_to_csc(&a);
        let pmat = CscMatrix::zeros((3, 3));
        let cost = [-grad.x, -grad.y, -grad.z];
        let cones = [SupportedConeT::NonnegativeConeT(m_lin), SupportedConeT::SecondOrderConeT(4), SupportedConeT::SecondOrderConeT(4)];
        let settings = DefaultSettingsBuilder::default().verbose(false).max_iter(50).build().map_err(|e| format!("clarabel settings: {e:?}"))?;
        let mut solver = DefaultSolver::new(&pmat, &cost, &a_csc, &b, &cones, settings).map_err(|e| format!("clarabel setup: {e:?}"))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            s => return Err(format!("clarabel: {s:?}")),
        }
        let x = Vector3::new(solver.solution.x[0], solver.solution.x[1], solver.solution.x[2]);
        if !x.iter().all(|v| v.is_finite()) {
            return Err("clarabel returned a non-finite step".into());
        }
        Ok(x)
    }
}

fn dense_to_csc(a: &[Vec<f64>]) -> CscMatrix<f64> {
    let (m, n) = (a.len(), a.first().map_or(0, |r| r.len()));
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        for (i, row) in a.iter().enumerate() {
            if row[j] != 0.0 {
                rowval.push(i);
                nzval.push(row[j]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// Unit directions spread over the sphere (Fibonacci lattice), deterministic.
pub fn sphere_directions(n: usize) -> Vec<Vector3<f64>> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = golden * i as f64;
            Vector3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

/// The camera pose at `p` looking at `target`, and the UR5 joints holding it (nearest to
/// `current`), if any.
pub fn reachable_pose(p: &Vector3<f64>, target: &Vector3<f64>, robot: &Robot, current: &Joints) -> (Isometry3<f64>, Option<Joints>) {
    let pose = crate::geometry::look_at(Point3::from(*p), Point3::from(*target));
    let tool0 = pose * robot.t_tool0_camera.inverse();
    (pose, ur5::nearest_solution(&tool0, current, &robot.limits))
}

/// Algorithm 1 from the current camera pose and joints. `keep_away` are extra stand-off
/// points besides the Gaussians' means (the fruits' centres are always added).
pub fn plan(field: &OcclusionField, fruits: &[PlannerFruit], camera: &Isometry3<f64>, joints: &Joints, robot: &Robot, params: &NbvParams) -> NbvResult {
    let p0 = camera.translation.vector;
    let n = field.len();
    let in_view = |f: &PlannerFruit| {
        let c = (camera.inverse() * Point3::from(f.target.center)).coords;
        robot.fov.map_or(c.z > 0.0, |fov| fov.contains(&c))
    };
    let raw_now: Vec<f64> = fruits.iter().map(|f| if params.current_view_in_frame && !in_view(f) { f64::INFINITY } else { field.raw_occlusion(&p0, &f.target) }).collect();
    // A fruit leaves the set once a view (this one included) saw it clearly enough, or (with
    // `skip_fitted`) once its returns fixed its centre and size.
    let observed = |i: usize| fruits[i].seen_occlusion_m.min(raw_now[i]) < params.occlusion_threshold_m || (params.skip_fitted && fruits[i].sphere_fit);
    let under: Vec<usize> = (0..fruits.len()).filter(|i| !observed(*i)).collect();
    let status_if_found = if under.is_empty() { NbvStatus::NothingToObserve } else { NbvStatus::Optimised };
    let chosen: Vec<usize> = if under.is_empty() { (0..fruits.len()).collect() } else { under.clone() };
    let targets: Vec<FruitTarget> = chosen.iter().map(|i| fruits[*i].target).collect();
    let occ = |p: &Vector3<f64>| -> Vec<f64> { targets.iter().map(|t| params.model.occlusion(field.raw_occlusion(p, t), n)).collect() };
    let centroid = if targets.is_empty() { p0 } else { targets.iter().map(|t| t.center).sum::<Vector3<f64>>() / targets.len() as f64 };
    let framing = match (params.frame_edge, robot.fov) {
        (Some(edge), Some(fov)) => Some(Framing { term: FrameTerm { fov, edge }, look_at: centroid }),
        _ => None,
    };
    let outside = |pose: &Isometry3<f64>| robot.fov.map(|fov| outside_frame(&fov, pose, &targets));
    let novelty = (params.view_novelty > 0.0).then(|| Novelty { weight: params.view_novelty, seen_from: chosen.iter().map(|i| fruits[*i].seen_from.clone()).collect() });
    let gain_at = |p: &Vector3<f64>| information_gain(field, &params.model, &targets, p, framing.as_ref(), novelty.as_ref());
    let ig_before = gain_at(&p0).0;
    let mut result = NbvResult {
        status: NbvStatus::FallbackCurrent,
        camera_pose: *camera,
        joints: *joints,
        reachable: true,
        ig_before,
        ig_after: ig_before,
        under_observed: under,
        targets: chosen,
        occlusion_before: occ(&p0),
        occlusion_after: occ(&p0),
        iterations: 0,
        solver_failures: 0,
        starts: 0,
        targets_outside_frame: outside(camera),
    };
    if targets.is_empty() {
        // No fruit at all: nothing to observe; the camera stays.
        result.status = NbvStatus::NothingToObserve;
        return result;
    }
    let all: Vec<FruitTarget> = fruits.iter().map(|f| f.target).collect();
    let cons = Constraints::new(params, field, &all, Some(centroid));

    let sphere_starts = |n: usize| -> Vec<Vector3<f64>> { sphere_directions(n).into_iter().map(|d| centroid + d * params.view_distance_m).filter(|p| cons.violation(p).is_none()).collect() };
    let mut starts: Vec<Vector3<f64>> = vec![p0];
    starts.extend(sphere_starts(params.starts as usize * 4));
    if starts.len() == 1 {
        // Targets near the far end of the reach, or a camera far to one side: the view sphere
        // meets the reachable space in a small cap the sparse sample can miss. Sample it
        // densely rather than rely on the current camera alone, whose view of the new targets
        // the IK may not reach.
        starts.extend(sphere_starts(params.starts as usize * 64));
    }
    // Prefer the starts facing the robot (nearest the shoulder) when there are many feasible
    // ones; with the novelty term, the starts with the highest gain (the new directions lie
    // away from the robot's side).
    if novelty.is_some() {
        let mut ranked: Vec<(f64, Vector3<f64>)> = starts[1..].iter().map(|s| (gain_at(s).0, *s)).collect();
        ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        starts.splice(1.., ranked.into_iter().map(|(_, s)| s));
    } else {
        starts[1..].sort_by(|a, b| (a - shoulder()).norm().total_cmp(&(b - shoulder()).norm()));
    }
    starts.truncate(params.starts as usize + 1);

    // Each start's accepted iterates, IG rising: when the IK rejects where a start ended, its
    // latest iterate the IK accepts still competes.
    let mut paths: Vec<Vec<(f64, Vector3<f64>)>> = Vec::new();
    for s in starts.iter() {
        if cons.violation(s).is_some() {
            continue;
        }
        result.starts += 1;
        let mut p = *s;
        let (mut ig, mut grad) = gain_at(&p);
        let mut path = vec![(ig, p)];
        let mut rho = params.trust_region_m;
        for _ in 0..params.iterations {
            if grad.norm() < 1e-15 || rho < params.min_step_m {
                break;
            }
            result.iterations += 1;
            match cons.step(&p, &grad, rho) {
                Ok(x) if cons.violation(&x).is_none() => {
                    let (ig_x, grad_x) = gain_at(&x);
                    if ig_x > ig {
                        (p, ig, grad) = (x, ig_x, grad_x);
                        path.push((ig, p));
                        rho = (rho * 1.5).min(4.0 * params.trust_region_m);
                    } else {
                        rho *= 0.5;
                    }
                }
                Ok(_) | Err(_) => {
                    result.solver_failures += 1;
                    rho *= 0.5;
                }
            }
        }
        paths.push(path);
    }
    let reachable = paths.iter().filter_map(|path| path.iter().rev().find_map(|(ig, p)| match reachable_pose(p, &centroid, robot, joints) {
        (pose, Some(q)) => Some((*ig, *p, pose, q)),
        _ => None,
    }));
    // The highest IG wins; the earlier start on a tie.
    if let Some((ig, p, pose, q)) = reachable.reduce(|best, c| if c.0.total_cmp(&best.0).is_gt() { c } else { best }) {
        result.status = status_if_found;
        result.camera_pose = pose;
        result.joints = q;
        result.ig_after = ig;
        result.occlusion_after = occ(&p);
        result.targets_outside_frame = outside(&pose);
    }
    result
}
