//! `ff3d nbv`: a planning problem as JSON in, the plan as JSON out (schema in the README).
//! Everything is in `base_link` with the UR5 base at the origin.

use super::frame::FieldOfView;
use super::gaussian::Gaussian;
use super::occlusion::{FruitTarget, OcclusionField};
use super::planner::{plan, NbvResult, PlannerFruit, Robot};
use super::ur5::{self, JointLimits};
use crate::params::{ParamValue, Params};
use crate::sensor::camera::CameraModel;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;
use serde_json::{json, Value};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GaussianIn {
    mean: [f64; 3],
    cov: Option<[[f64; 3]; 3]>,
    /// Orientation [x, y, z, w] and standard deviations, instead of `cov`.
    rotation: Option<[f64; 4]>,
    scale: Option<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FruitIn {
    center: [f64; 3],
    radius: f64,
    id: Option<u32>,
    /// Smallest un-normalised occlusion a past view saw it with (m); absent: never measured.
    seen_occlusion: Option<f64>,
    /// Its centre and size come from a trusted sphere fit (with `nbv.skip_fitted` it is not a
    /// target); absent: false.
    #[serde(default)]
    sphere_fit: bool,
    /// Camera positions of the earlier views that detected it (`nbv.view_novelty`); absent:
    /// none.
    #[serde(default)]
    seen_from: Vec<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraIn {
    position: [f64; 3],
    orientation: [f64; 4],
    /// The image size and pinhole matrix (as in CameraInfo); absent: the field of view is not
    /// known (no frame term, no `targets_outside_frame`).
    image: Option<ImageIn>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ImageIn {
    width: u32,
    height: u32,
    /// Row-major 3x3 intrinsic matrix [fx, 0, cx, 0, fy, cy, 0, 0, 1].
    k: [f64; 9],
}

fn field_of_view(image: &ImageIn) -> Result<FieldOfView, String> {
    let [fx, _, cx, _, fy, cy, ..] = image.k;
    if image.width == 0 || image.height == 0 {
        return Err(format!("camera.image: size must be positive, got {}x{}", image.width, image.height));
    }
    if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()) {
        return Err(format!("camera.image.k: focal lengths must be finite and positive and the principal point finite, got fx {fx}, fy {fy}, cx {cx}, cy {cy}"));
    }
    // The field of view is a pinhole's: a skew or a last row other than [0, 0, 1] would be
    // left out without a word.
    let [_, skew, _, k10, _, _, k20, k21, k22] = image.k;
    if [skew, k10, k20, k21] != [0.0; 4] || k22 != 1.0 {
        return Err(format!("camera.image.k: must be a pinhole's [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), got {:?}", image.k));
    }
    // Outside the image the frame's half-width on that side is 0: nothing would be in view.
    if !((0.0..image.width as f64).contains(&cx) && (0.0..image.height as f64).contains(&cy)) {
        return Err(format!("camera.image.k: the principal point ({cx}, {cy}) must lie inside the {}x{} image", image.width, image.height));
    }
    Ok(FieldOfView::from_camera(&CameraModel::pinhole(image.width, image.height, fx, fy, cx, cy)))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneIn {
    #[serde(default)]
    gaussians: Vec<GaussianIn>,
    fruits: Vec<FruitIn>,
    camera: CameraIn,
    /// Current UR5 joints (rad); absent: the IK solution of the camera pose nearest HOME.
    joints: Option<[f64; 6]>,
    /// `nbv.*` parameters by their short name (e.g. "model": "beer_lambert").
    #[serde(default)]
    params: serde_json::Map<String, Value>,
}

fn unit_quaternion(q: [f64; 4], what: &str) -> Result<UnitQuaternion<f64>, String> {
    crate::geometry::unit_quaternion(q).map_err(|e| format!("{what}: quaternion [x, y, z, w] must have unit norm (within tf2's tolerance): {e}"))
}

fn to_param(v: &Value) -> Option<ParamValue> {
    Some(match v {
        Value::Bool(b) => ParamValue::Bool(*b),
        Value::Number(n) if n.is_i64() => ParamValue::Integer(n.as_i64()?),
        Value::Number(n) => ParamValue::Double(n.as_f64()?),
        Value::String(s) => ParamValue::String(s.clone()),
        Value::Array(a) => ParamValue::DoubleArray(a.iter().map(|x| x.as_f64()).collect::<Option<Vec<_>>>()?),
        _ => return None,
    })
}

/// Parses and solves one problem; every error names the field at fault.
pub fn run(input: &str, base: &Params) -> Result<Value, String> {
    let scene: SceneIn = serde_json::from_str(input).map_err(|e| format!("scene JSON: {e}"))?;
    let mut params = base.clone();
    for (k, v) in &scene.params {
        let key = format!("nbv.{k}");
        let value = to_param(v).ok_or_else(|| format!("params.{k}: unsupported value {v}"))?;
        params.set(&key, &value).map_err(|e| format!("params.{k}: {e}"))?;
    }
    params.validate().map_err(|e| format!("params: {e}"))?;
    let nbv = params.nbv.to_nbv().map_err(|e| e.to_string())?;
    let mut gaussians = Vec::with_capacity(scene.gaussians.len());
    for (i, g) in scene.gaussians.iter().enumerate() {
        let mean = Vector3::from(g.mean);
        let made = match (&g.cov, &g.rotation, &g.scale) {
            (Some(c), None, None) => Gaussian::from_covariance(mean, Matrix3::from_fn(|r, k| c[r][k]), 0.0),
            (None, Some(q), Some(s)) => unit_quaternion(*q, &format!("gaussians[{i}].rotation")).and_then(|q| Gaussian::from_rotation_scales(mean, q, Vector3::from(*s))),
            _ => Err("give either cov, or rotation and scale".into()),
        };
        let g = made.map_err(|e| format!("gaussians[{i}]: {e}"))?;
        // A micron to a kilometre: beyond these the whitened ray overflows or vanishes.
        if !g.scales.iter().all(|s| (1e-6..=1e3).contains(s)) {
            return Err(format!("gaussians[{i}]: standard deviations must be within 1e-6..1e3 m, got [{:e}, {:e}, {:e}]", g.scales.x, g.scales.y, g.scales.z));
        }
        gaussians.push(g);
    }
    let mut fruits: Vec<PlannerFruit> = Vec::with_capacity(scene.fruits.len());
    for (i, f) in scene.fruits.iter().enumerate() {
        if !(f.radius > 0.0 && f.radius.is_finite()) || !f.center.iter().all(|v| v.is_finite()) {
            return Err(format!("fruits[{i}]: centre must be finite and radius > 0"));
        }
        if let Some(o) = f.seen_occlusion.filter(|o| !(o.is_finite() && *o >= 0.0)) {
            return Err(format!("fruits[{i}].seen_occlusion must be a finite Σ∫g ≥ 0 (leave it out for a fruit no view has seen), got {o}"));
        }
        if let Some(k) = f.seen_from.iter().position(|c| !c.iter().all(|v| v.is_finite())) {
            return Err(format!("fruits[{i}].seen_from[{k}] must be finite"));
        }
        let id = f.id.unwrap_or(i as u32);
        // The output names fruits by id (under_observed, targets): two alike would be ambiguous.
        if let Some(k) = fruits.iter().position(|g| g.id == id) {
            return Err(format!("fruits[{i}]: id {id} is already fruits[{k}]'s (an absent id is the fruit's index)"));
        }
        fruits.push(PlannerFruit {
            id,
            target: FruitTarget { center: Vector3::from(f.center), radius: f.radius },
            seen_occlusion_m: f.seen_occlusion.unwrap_or(f64::INFINITY),
            sphere_fit: f.sphere_fit,
            seen_from: f.seen_from.iter().map(|c| Vector3::from(*c)).collect(),
        });
    }
    if !scene.camera.position.iter().all(|v| v.is_finite()) {
        return Err("camera.position must be finite".into());
    }
    let rotation = unit_quaternion(scene.camera.orientation, "camera.orientation")?;
    let camera = Isometry3::from_parts(Translation3::from(Vector3::from(scene.camera.position)), rotation);
    let fov = scene.camera.image.as_ref().map(field_of_view).transpose()?;
    if params.nbv.frame_term && fov.is_none() {
        return Err("params.frame_term needs camera.image (the frame is the image's)".into());
    }
    let robot = Robot { t_tool0_camera: params.nbv.t_tool0_camera().map_err(|e| e.to_string())?, limits: JointLimits::default(), fov };
    let joints = match scene.joints {
        Some(j) if j.iter().all(|v| v.is_finite()) => j,
        Some(_) => return Err("joints must be finite".into()),
        None => ur5::nearest_solution(&(camera * robot.t_tool0_camera.inverse()), &ur5::HOME, &robot.limits)
            .ok_or("camera: the UR5 cannot hold this camera pose (give `joints` to plan from it anyway)")?,
    };
    let field = OcclusionField::new(gaussians, nbv.cull_sigma);
    let t = std::time::Instant::now();
    let n = field.len();
    let occlusion: Vec<f64> = fruits.iter().map(|f| nbv.model.occlusion(field.raw_occlusion(&camera.translation.vector, &f.target), n)).collect();
    let raw: Vec<f64> = fruits.iter().map(|f| field.raw_occlusion(&camera.translation.vector, &f.target)).collect();
    let mut r = plan(&field, &fruits, &camera, &joints, &robot, &nbv);
    // A fallback, or nothing to observe, returns the current camera and the given joints:
    // reachable only if those joints hold that camera (`joints` given to plan from an arm that
    // does not hold it).
    if r.status != crate::nbv::planner::NbvStatus::Optimised {
        let held = ur5::forward(&r.joints) * robot.t_tool0_camera;
        let (dp, da) = ((held.translation.vector - r.camera_pose.translation.vector).norm(), held.rotation.angle_to(&r.camera_pose.rotation));
        if !(dp < 1e-6 && da < 1e-6) {
            r.reachable = false;
        }
    }
    let ms = t.elapsed().as_secs_f64() * 1e3;
    // JSON would print a NaN as null: say so instead of handing it on.
    let numbers = occlusion.iter().chain(&raw).chain(&r.occlusion_after).chain([&r.ig_before, &r.ig_after]);
    if !numbers.into_iter().all(|v| v.is_finite()) {
        return Err("the occlusion levels or information gain came out non-finite for this scene (extreme Gaussians?)".into());
    }
    Ok(result_json(&r, &fruits, occlusion, raw, ms))
}

fn pose_json(p: &Isometry3<f64>) -> Value {
    let q = p.rotation.coords;
    json!({ "position": [p.translation.x, p.translation.y, p.translation.z], "orientation": [q.x, q.y, q.z, q.w] })
}

fn result_json(r: &NbvResult, fruits: &[PlannerFruit], occlusion: Vec<f64>, raw: Vec<f64>, ms: f64) -> Value {
    let mut best = pose_json(&r.camera_pose);
    best["joints"] = json!(r.joints);
    best["reachable"] = json!(r.reachable);
    json!({
        "occlusion": occlusion,
        "occlusion_unnormalised_m": raw,
        "under_observed": r.under_observed.iter().map(|i| fruits[*i].id).collect::<Vec<_>>(),
        "targets": r.targets.iter().map(|i| fruits[*i].id).collect::<Vec<_>>(),
        "best_view": best,
        "information_gain": { "before": r.ig_before, "after": r.ig_after },
        "occlusion_after": r.occlusion_after,
        "status": r.status,
        "iterations": r.iterations,
        "starts": r.starts,
        "solver_failures": r.solver_failures,
        "targets_outside_frame": r.targets_outside_frame,
        "time_ms": ms,
    })
}
