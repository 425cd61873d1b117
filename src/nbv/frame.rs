//! Where a target falls in the image of the camera the planner places: at a position, looking
//! at a point ([`crate::geometry::look_at`], image x horizontal). The paper's information gain
//! counts a target however far outside the frame it lies; with [`FrameTerm`] the planner
//! counts each target's gain only as far as the target is inside the frame, away from its edge.

use crate::sensor::camera::CameraModel;
use nalgebra::{Point3, Vector3};

/// The image's extent about the optical axis, as the tangents of its half-angles (pinhole;
/// the nearer image border on each side of the principal point, so the whole range is in the
/// image).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldOfView {
    pub tan_half_x: f64,
    pub tan_half_y: f64,
}

impl FieldOfView {
    pub fn from_camera(m: &CameraModel) -> Self {
        // Pixel centres run from 0 to width − 1, so the image's edges are at −0.5 and width − 0.5.
        let half_x = (m.cx + 0.5).min(m.width as f64 - 0.5 - m.cx).max(0.0);
        let half_y = (m.cy + 0.5).min(m.height as f64 - 0.5 - m.cy).max(0.0);
        FieldOfView { tan_half_x: half_x / m.fx, tan_half_y: half_y / m.fy }
    }

    /// How far toward the frame's edge a point at `c` in the camera's optical frame (z forward)
    /// lies: 0 on the optical axis, 1 on the edge of a rounded rectangle (superellipse of
    /// order 8) inside the image, more outside it; infinite behind the camera.
    pub fn edge_ratio(&self, c: &Vector3<f64>) -> f64 {
        if c.z <= 1e-9 {
            return f64::INFINITY;
        }
        let u = (c.x / c.z / self.tan_half_x).abs();
        let v = (c.y / c.z / self.tan_half_y).abs();
        // Scaled by the larger so the 8th powers stay finite far outside the image.
        let m = u.max(v);
        if m == 0.0 {
            return 0.0;
        }
        m * ((u / m).powi(8) + (v / m).powi(8)).powf(0.125)
    }

    /// Whether a point at `c` in the camera's optical frame projects into the image.
    pub fn contains(&self, c: &Vector3<f64>) -> bool {
        c.z > 1e-9 && (c.x / c.z).abs() <= self.tan_half_x && (c.y / c.z).abs() <= self.tan_half_y
    }

    /// [`Self::edge_ratio`] of `target` (base_link) for a camera at `eye` looking at `look_at`
    /// as [`crate::geometry::look_at`] orients it.
    pub fn edge_ratio_looking_at(&self, eye: &Vector3<f64>, look_at: &Vector3<f64>, target: &Vector3<f64>) -> f64 {
        let pose = crate::geometry::look_at(Point3::from(*eye), Point3::from(*look_at));
        self.edge_ratio(&(pose.inverse() * Point3::from(*target)).coords)
    }
}

/// The planner's frame term: a target's gain is weighted by its edge ratio, fully up to
/// `edge` − 0.1, not at all from `edge` + 0.1, by a half cosine between (one half at `edge`).
/// Flat inside, so targets well within the frame pull the camera nowhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTerm {
    pub fov: FieldOfView,
    pub edge: f64,
}

/// Half the width of [`FrameTerm::weight`]'s fall, in edge ratio.
const HALF_FALL: f64 = 0.1;
/// Central-difference step of the weight's gradient (m).
const GRADIENT_STEP_M: f64 = 1e-5;

impl FrameTerm {
    /// The weight of `target`'s gain for a camera at `eye` looking at `look_at`.
    pub fn weight(&self, eye: &Vector3<f64>, look_at: &Vector3<f64>, target: &Vector3<f64>) -> f64 {
        let r = self.fov.edge_ratio_looking_at(eye, look_at, target);
        let t = (r - (self.edge - HALF_FALL)) / (2.0 * HALF_FALL);
        if t <= 0.0 {
            1.0
        } else if t >= 1.0 || !t.is_finite() {
            0.0
        } else {
            0.5 * (1.0 + (std::f64::consts::PI * t).cos())
        }
    }

    /// The weight and its gradient in the camera position (the look-at point held fixed), by
    /// central differences: the weight is a cheap closed form of the position, unlike the
    /// occlusion integrals, whose gradient is analytic.
    pub fn weight_grad(&self, eye: &Vector3<f64>, look_at: &Vector3<f64>, target: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let w = self.weight(eye, look_at, target);
        let mut g = Vector3::zeros();
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = GRADIENT_STEP_M;
            g[k] = (self.weight(&(eye + e), look_at, target) - self.weight(&(eye - e), look_at, target)) / (2.0 * GRADIENT_STEP_M);
        }
        (w, g)
    }
}
