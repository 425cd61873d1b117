//! Obstacle Gaussians (paper 4.3.1): the points that belong to no fruit, voxelized, one
//! anisotropic Gaussian per voxel with enough points, Σ = R S Sᵀ Rᵀ.
//!
//! The global set is updated incrementally: each voxel keeps the raw moments of every point
//! it ever received (count, Σx, Σxxᵀ, relative to the voxel centre for precision), so a view
//! that sees more of a leaf refines its Gaussian instead of stacking a second one on it.

use nalgebra::{Matrix3, SymmetricEigen, UnitQuaternion, Vector3};
use std::collections::HashMap;

/// An unnormalised Gaussian exp(−½ (X−μ)ᵀ Σ⁻¹ (X−μ)): 1 at its mean.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    pub mean: Vector3<f64>,
    pub cov: Matrix3<f64>,
    /// Whitening: Σ⁻¹ = Wᵀ W (W = S⁻¹ Rᵀ), so the exponent is −½ |W (X−μ)|².
    pub whiten: Matrix3<f64>,
    /// Principal axes (columns of R) and standard deviations (diagonal of S).
    pub rotation: UnitQuaternion<f64>,
    pub scales: Vector3<f64>,
}

impl Gaussian {
    /// From mean, orientation and per-axis standard deviations (Σ = R S Sᵀ Rᵀ).
    pub fn from_rotation_scales(mean: Vector3<f64>, rotation: UnitQuaternion<f64>, scales: Vector3<f64>) -> Result<Gaussian, String> {
        if !scales.iter().all(|s| s.is_finite() && *s > 0.0) {
            return Err(format!("scales must be finite and positive, got [{}, {}, {}]", scales.x, scales.y, scales.z));
        }
        if !mean.iter().all(|v| v.is_finite()) {
            return Err("mean must be finite".into());
        }
        let r = rotation.to_rotation_matrix().into_inner();
        let s = Matrix3::from_diagonal(&scales);
        let cov = r * s * s * r.transpose();
        let whiten = Matrix3::from_diagonal(&scales.map(|v| 1.0 / v)) * r.transpose();
        Ok(Gaussian { mean, cov, whiten, rotation, scales })
    }

    /// From a covariance matrix (symmetric positive definite); its eigen-decomposition gives
    /// R and S. Scales below `min_scale` are raised to it.
    pub fn from_covariance(mean: Vector3<f64>, cov: Matrix3<f64>, min_scale: f64) -> Result<Gaussian, String> {
        if !cov.iter().all(|v| v.is_finite()) {
            return Err("covariance must be finite".into());
        }
        if (cov - cov.transpose()).abs().max() > 1e-9 * cov.abs().max().max(1e-12) {
            return Err("covariance must be symmetric".into());
        }
        let eig = SymmetricEigen::new(cov);
        if eig.eigenvalues.iter().any(|l| *l <= 0.0 && min_scale <= 0.0) {
            return Err(format!("covariance is not positive definite (eigenvalues {:.3e}, {:.3e}, {:.3e})", eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]));
        }
        let scales = eig.eigenvalues.map(|l| l.max(0.0).sqrt().max(min_scale));
        let mut axes = eig.eigenvectors;
        if axes.determinant() < 0.0 {
            axes.set_column(2, &(-axes.column(2)));
        }
        let rotation = UnitQuaternion::from_matrix(&axes);
        Gaussian::from_rotation_scales(mean, rotation, scales)
    }

    /// exp(−½ (X−μ)ᵀ Σ⁻¹ (X−μ)).
    pub fn value(&self, x: &Vector3<f64>) -> f64 {
        (-0.5 * (self.whiten * (x - self.mean)).norm_squared()).exp()
    }

    /// Half extents of the axis-aligned box holding the `k`-sigma ellipsoid: k·√Σᵢᵢ.
    pub fn half_extents(&self, k: f64) -> Vector3<f64> {
        Vector3::new(self.cov[(0, 0)].sqrt(), self.cov[(1, 1)].sqrt(), self.cov[(2, 2)].sqrt()) * k
    }
}

/// How obstacle points become Gaussians.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleParams {
    /// Voxel edge (m).
    pub voxel_size: f64,
    /// Voxels with fewer points give no Gaussian.
    pub min_points: u32,
    /// Standard deviations are floored at this (m): a flat leaf patch would otherwise give a
    /// degenerate Σ.
    pub min_scale: f64,
}

impl Default for ObstacleParams {
    fn default() -> Self {
        crate::params::Params::default().obstacles.to_obstacles()
    }
}

#[derive(Debug, Clone, Default)]
struct Moments {
    count: u64,
    sum: Vector3<f64>,
    outer: Matrix3<f64>,
}

/// The global obstacle set: per-voxel moments in `base_link`, Gaussians refitted for the
/// voxels a view touched.
#[derive(Debug, Clone)]
pub struct ObstacleMap {
    pub params: ObstacleParams,
    voxels: HashMap<[i32; 3], Moments>,
    gaussians: HashMap<[i32; 3], Gaussian>,
    /// Stable order of `gaussians` for callers that index them.
    order: Vec<[i32; 3]>,
    pub points_added: u64,
}

impl ObstacleMap {
    pub fn new(params: ObstacleParams) -> Self {
        ObstacleMap { params, voxels: HashMap::new(), gaussians: HashMap::new(), order: Vec::new(), points_added: 0 }
    }

    fn key(&self, p: &Vector3<f64>) -> [i32; 3] {
        let s = self.params.voxel_size;
        [(p.x / s).floor() as i32, (p.y / s).floor() as i32, (p.z / s).floor() as i32]
    }

    fn voxel_centre(&self, k: [i32; 3]) -> Vector3<f64> {
        let s = self.params.voxel_size;
        Vector3::new((k[0] as f64 + 0.5) * s, (k[1] as f64 + 0.5) * s, (k[2] as f64 + 0.5) * s)
    }

    /// Adds one view's obstacle points (base frame; non-finite ones skipped) and refits the
    /// Gaussians of the voxels they fell in. Returns how many points were added.
    pub fn add_points(&mut self, points: &[Vector3<f64>]) -> usize {
        let mut touched: Vec<[i32; 3]> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        let mut added = 0;
        for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
            let k = self.key(p);
            let local = p - self.voxel_centre(k);
            let m = self.voxels.entry(k).or_default();
            m.count += 1;
            m.sum += local;
            m.outer += local * local.transpose();
            added += 1;
            if seen.insert(k) {
                touched.push(k);
            }
        }
        for k in touched {
            let m = &self.voxels[&k];
            if m.count < self.params.min_points as u64 {
                continue;
            }
            let n = m.count as f64;
            let mean_local = m.sum / n;
            let cov = m.outer / n - mean_local * mean_local.transpose();
            let cov = (cov + cov.transpose()) * 0.5;
            if let Ok(g) = Gaussian::from_covariance(mean_local + self.voxel_centre(k), cov, self.params.min_scale) {
                if self.gaussians.insert(k, g).is_none() {
                    self.order.push(k);
                }
            }
        }
        self.points_added += added as u64;
        added
    }

    /// The Gaussians, in the order their voxels first qualified (stable across updates).
    pub fn gaussians(&self) -> Vec<Gaussian> {
        self.order.iter().map(|k| self.gaussians[k].clone()).collect()
    }

    pub fn len(&self) -> usize {
        self.order.len()
    }

    pub fn is_empty(&self) -> bool {
        self.order.is_empty()
    }
}

/// Fits the Gaussians of one point set from scratch (what the incremental map gives after a
/// single `add_points`).
pub fn fit_gaussians(points: &[Vector3<f64>], params: &ObstacleParams) -> Vec<Gaussian> {
    let mut m = ObstacleMap::new(params.clone());
    m.add_points(points);
    m.gaussians()
}

/// The paper's collision index i(X) = (1/n) Σ exp(−½ (X−μ)ᵀ Σ⁻¹ (X−μ)).
pub fn collision_index(gaussians: &[Gaussian], x: &Vector3<f64>) -> f64 {
    if gaussians.is_empty() {
        return 0.0;
    }
    gaussians.iter().map(|g| g.value(x)).sum::<f64>() / gaussians.len() as f64
}
