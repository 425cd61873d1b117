//! Occlusion level of a fruit (paper 4.3.2): the line integral of the collision index along
//! the segment from the camera to the fruit's surface, in closed form per Gaussian.
//!
//! For x(s) = o + s·u with |u| = 1 and whitened w(s) = W(o − μ) + s·Wu = o' + s·u', the
//! integrand is g(s) = exp(−½|o' + s u'|²) = exp(−½D²)·exp(−½α²(s − s*)²) with α = |u'|,
//! s* = −u'·o'/α², D² = |o'|² − (u'·o')²/α², so
//!   J0 = ∫₀^{s1} g ds = e^{−D²/2} · √(π/2)/α · [erf((α s1 + β)/√2) − erf(β/√2)],  β = u'·o'/α.
//! The gradient needs J1 = ∫ s g and J2 = ∫ s² g, also closed form (integration by parts):
//!   J1 = s* J0 + (g(0) − g(s1))/α²,
//!   J2 = 2 s* J1 − s*² J0 + (J0 − (s1 − s*) g(s1) − s* g(0))/α².

use super::gaussian::Gaussian;
use nalgebra::{Matrix3, Vector3};
use parry3d::bounding_volume::Aabb;
use parry3d::partitioning::{Bvh, BvhBuildStrategy};
use parry3d::query::Ray;

const SQRT_HALF_PI: f64 = 1.253_314_137_315_500_3;

/// erf(b) − erf(a) without the cancellation of two values near ±1.
fn erf_diff(a: f64, b: f64) -> f64 {
    if a >= 0.0 && b >= 0.0 {
        libm::erfc(a) - libm::erfc(b)
    } else if a <= 0.0 && b <= 0.0 {
        libm::erfc(-b) - libm::erfc(-a)
    } else {
        libm::erf(b) - libm::erf(a)
    }
}

/// ∫_{t0}^{t1} exp(−½ (o + t d − μ)ᵀ Σ⁻¹ (o + t d − μ)) dt, in units of t (DESIGN.md's formula;
/// multiply by |d| for a length).
pub fn line_integral(g: &Gaussian, o: &Vector3<f64>, d: &Vector3<f64>, t0: f64, t1: f64) -> f64 {
    let op = g.whiten * (o - g.mean);
    let dp = g.whiten * d;
    let a = dp.norm_squared();
    if a <= 0.0 {
        return g.value(o) * (t1 - t0);
    }
    let b = dp.dot(&op);
    let c = op.norm_squared();
    let k = (a / 2.0).sqrt();
    (-(c - b * b / a).max(0.0) / 2.0).exp() * (std::f64::consts::PI / (2.0 * a)).sqrt() * erf_diff(k * (t0 + b / a), k * (t1 + b / a))
}

/// The integral over the segment from `o` along the unit direction `u` for length `s1`, and
/// its partial derivatives: (J, ∂J/∂o, ∂J/∂u (u as a free vector), ∂J/∂s1).
pub fn segment_integral_grad(g: &Gaussian, o: &Vector3<f64>, u: &Vector3<f64>, s1: f64) -> (f64, Vector3<f64>, Vector3<f64>, f64) {
    let op = g.whiten * (o - g.mean);
    let up = g.whiten * u;
    let a2 = up.norm_squared();
    let alpha = a2.sqrt();
    let beta = up.dot(&op) / alpha;
    let s_star = -up.dot(&op) / a2;
    let d2 = (op.norm_squared() - beta * beta).max(0.0);
    let j0 = (-d2 / 2.0).exp() * SQRT_HALF_PI / alpha * erf_diff(beta / std::f64::consts::SQRT_2, (alpha * s1 + beta) / std::f64::consts::SQRT_2);
    let g0 = (-0.5 * op.norm_squared()).exp();
    let g1 = (-0.5 * (op + up * s1).norm_squared()).exp();
    let j1 = s_star * j0 + (g0 - g1) / a2;
    let j2 = 2.0 * s_star * j1 - s_star * s_star * j0 + (j0 - (s1 - s_star) * g1 - s_star * g0) / a2;
    let wt: Matrix3<f64> = g.whiten.transpose();
    let d_o = -(wt * (op * j0 + up * j1));
    let d_u = -(wt * (op * j1 + up * j2));
    (j0, d_o, d_u, g1)
}

/// The integral along the segment only (no gradient).
pub fn segment_integral(g: &Gaussian, o: &Vector3<f64>, u: &Vector3<f64>, s1: f64) -> f64 {
    line_integral(g, o, u, 0.0, s1)
}

/// A fruit as the planner sees it: a sphere in `base_link`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FruitTarget {
    pub center: Vector3<f64>,
    pub radius: f64,
}

/// The obstacle set with a BVH over each Gaussian's `cull_sigma` box, so a ray only visits the
/// Gaussians it passes near. A culled Gaussian's integrand is below exp(−cull_sigma²/2)
/// everywhere on the ray.
pub struct OcclusionField {
    pub gaussians: Vec<Gaussian>,
    pub cull_sigma: f64,
    bvh: Option<Bvh>,
}

impl OcclusionField {
    pub fn new(gaussians: Vec<Gaussian>, cull_sigma: f64) -> Self {
        let bvh = (!gaussians.is_empty() && cull_sigma.is_finite()).then(|| {
            let aabbs: Vec<Aabb> = gaussians
                .iter()
                .map(|g| {
                    let h = g.half_extents(cull_sigma);
                    let lo = g.mean - h;
                    let hi = g.mean + h;
                    // f32 boxes rounded outwards so culling never drops a Gaussian the f64 box holds.
                    let pad = 1e-5 * (1.0 + g.mean.abs().max()) as f32;
                    Aabb::new(
                        [lo.x as f32 - pad, lo.y as f32 - pad, lo.z as f32 - pad].into(),
                        [hi.x as f32 + pad, hi.y as f32 + pad, hi.z as f32 + pad].into(),
                    )
                })
                .collect();
            Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs)
        });
        OcclusionField { gaussians, cull_sigma, bvh }
    }

    pub fn len(&self) -> usize {
        self.gaussians.len()
    }

    pub fn is_empty(&self) -> bool {
        self.gaussians.is_empty()
    }

    /// Indices of the Gaussians whose cull box the segment o → o + s1·u touches.
    fn near_segment(&self, o: &Vector3<f64>, u: &Vector3<f64>, s1: f64, out: &mut Vec<u32>) {
        out.clear();
        match &self.bvh {
            None => out.extend(0..self.gaussians.len() as u32),
            Some(bvh) => {
                let d = u * s1;
                let ray = Ray::new([o.x as f32, o.y as f32, o.z as f32].into(), [d.x as f32, d.y as f32, d.z as f32].into());
                out.extend(bvh.leaves(|node| node.cast_ray(&ray, 1.0 + 1e-4) <= 1.0 + 1e-4));
            }
        }
    }

    /// The segment camera → fruit surface: unit direction and length (0 when the camera is in
    /// the fruit).
    fn segment(camera: &Vector3<f64>, fruit: &FruitTarget) -> Option<(Vector3<f64>, f64, f64)> {
        let v = fruit.center - camera;
        let len = v.norm();
        (len > 1e-12).then(|| (v / len, (len - fruit.radius).max(0.0), len))
    }

    /// Un-normalised occlusion Σ_g ∫ g(X) dX along camera → fruit surface (m): the paper's
    /// I(v) times the number of Gaussians.
    pub fn raw_occlusion(&self, camera: &Vector3<f64>, fruit: &FruitTarget) -> f64 {
        let Some((u, s1, _)) = Self::segment(camera, fruit) else { return 0.0 };
        if s1 <= 0.0 {
            return 0.0;
        }
        let mut near = Vec::new();
        self.near_segment(camera, &u, s1, &mut near);
        near.iter().map(|i| segment_integral(&self.gaussians[*i as usize], camera, &u, s1)).sum()
    }

    /// The same without culling: every Gaussian (the reference for tests and the benchmark).
    pub fn raw_occlusion_all(&self, camera: &Vector3<f64>, fruit: &FruitTarget) -> f64 {
        let Some((u, s1, _)) = Self::segment(camera, fruit) else { return 0.0 };
        self.gaussians.iter().map(|g| segment_integral(g, camera, &u, s1)).sum()
    }

    /// Un-normalised occlusion and its gradient with respect to the camera position.
    pub fn raw_occlusion_grad(&self, camera: &Vector3<f64>, fruit: &FruitTarget) -> (f64, Vector3<f64>) {
        let Some((u, s1, len)) = Self::segment(camera, fruit) else { return (0.0, Vector3::zeros()) };
        if s1 <= 0.0 {
            return (0.0, Vector3::zeros());
        }
        let mut near = Vec::new();
        self.near_segment(camera, &u, s1, &mut near);
        let (mut total, mut grad) = (0.0, Vector3::zeros());
        // o = p, u = (f − p)/L, s1 = L − r:  ∂u/∂p = −(I − uuᵀ)/L,  ∂s1/∂p = −u.
        let proj = Matrix3::identity() - u * u.transpose();
        for i in &near {
            let (j, d_o, d_u, d_s1) = segment_integral_grad(&self.gaussians[*i as usize], camera, &u, s1);
            total += j;
            grad += d_o - proj * d_u / len - u * d_s1;
        }
        (total, grad)
    }
}

/// How occlusion becomes information gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VisibilityModel {
    /// The paper: I(v) = (1/n) Σ ∫ gᵢ, IG = Σ (1 − I).
    Paper,
    /// Beer–Lambert: visibility exp(−κ Σ ∫ gᵢ) with the un-normalised index; IG = Σ visibility.
    BeerLambert { extinction_per_m: f64 },
}

impl VisibilityModel {
    /// The fruit's contribution to IG from its un-normalised occlusion `raw` (m) with `n`
    /// Gaussians, and d(contribution)/d(raw).
    pub fn gain(&self, raw: f64, n: usize) -> (f64, f64) {
        match self {
            VisibilityModel::Paper => {
                let n = n.max(1) as f64;
                (1.0 - raw / n, -1.0 / n)
            }
            VisibilityModel::BeerLambert { extinction_per_m } => {
                let v = (-extinction_per_m * raw).exp();
                (v, -extinction_per_m * v)
            }
        }
    }

    /// The occlusion level this model reports: the paper's I(v), or 1 − visibility.
    pub fn occlusion(&self, raw: f64, n: usize) -> f64 {
        match self {
            VisibilityModel::Paper => raw / n.max(1) as f64,
            VisibilityModel::BeerLambert { .. } => 1.0 - self.gain(raw, n).0,
        }
    }
}
