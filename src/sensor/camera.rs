//! Camera model from `sensor_msgs/CameraInfo`: intrinsics K (or P for rectified images) and
//! distortion D (`plumb_bob` / `rational_polynomial`, or `equidistant` fisheye), with the
//! message's binning and region of interest applied as image_geometry applies them,
//! projecting points in the optical frame (z forward, x right, y down) to pixels. Pixel
//! centres sit at integer coordinates, as in ROS and OpenCV.

use crate::msgs::{CameraInfo, Header, RegionOfInterest};

#[derive(Debug, Clone, PartialEq)]
pub enum Distortion {
    None,
    /// k1, k2, p1, p2, k3, for `rational_polynomial` k4, k5, k6, and with 12 or 14
    /// coefficients OpenCV's thin-prism terms s1, s2, s3, s4.
    PlumbBob([f64; 12]),
    /// Kannala–Brandt fisheye: k1..k4.
    Equidistant([f64; 4]),
}

#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// K[0][1]: zero unless the pixel axes are not perpendicular.
    pub skew: f64,
    pub distortion: Distortion,
    /// The largest undistorted normalized radius (|(x/z, y/z)|) the lens model maps one to
    /// one. The distortion polynomials turn back beyond it and would fold points far outside
    /// the camera's view (a 360° Lidar sees them) back into the image.
    max_radius: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("CameraInfo has a zero image size ({width}x{height})")]
    ZeroSize { width: u32, height: u32 },
    #[error("CameraInfo {matrix} has a non-positive or non-finite focal length (fx {fx}, fy {fy})")]
    BadFocal { matrix: &'static str, fx: f64, fy: f64 },
    #[error("CameraInfo distortion model '{0}' is not supported (plumb_bob, rational_polynomial, equidistant)")]
    UnsupportedModel(String),
    #[error("CameraInfo distortion '{model}' needs {expected} coefficients, D has {actual}")]
    WrongCoefficientCount { model: String, expected: String, actual: usize },
    #[error("CameraInfo has distortion coefficients but no distortion_model: which lens model they belong to is unknown")]
    NoModel,
    #[error("CameraInfo rational_polynomial has non-zero tilt coefficients (D[12], D[13]: a tilted sensor), which ff3d does not model")]
    Tilted,
    #[error("CameraInfo has a non-finite value in K or D (or, for a rectified image, in P or R)")]
    NonFinite,
    #[error("CameraInfo roi (x_offset {x}, y_offset {y}, {w}x{h}) does not lie inside its {width}x{height} image")]
    BadRoi { x: u32, y: u32, w: u32, h: u32, width: u32, height: u32 },
    #[error("CameraInfo binning {bx}x{by} leaves no pixel of its {w}x{h} region")]
    BadBinning { bx: u32, by: u32, w: u32, h: u32 },
    #[error("CameraInfo R is not the identity (a stereo pair's rectification rotation); ff3d projects rectified images of a single camera, whose R is the identity")]
    RectificationRotation,
    #[error("CameraInfo P has a translation (P[3] {tx}, P[7] {ty}: the second camera of a stereo pair); ff3d projects rectified images of a single camera")]
    StereoTranslation { tx: f64, ty: f64 },
}

/// The normalized radius at which every lens model is cut off: 89.5° off the optical axis.
const MAX_RADIUS_CAP: f64 = 114.59;

impl CameraModel {
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraModel { width, height, fx, fy, cx, cy, skew: 0.0, distortion: Distortion::None, max_radius: f64::INFINITY }
    }

    /// This model with a lens distortion (and the radius up to which it maps one to one).
    pub fn with_distortion(mut self, distortion: Distortion) -> Self {
        self.max_radius = monotonic_radius(&distortion);
        self.distortion = distortion;
        self
    }

    /// The undistorted normalized radius beyond which [`CameraModel::project`] refuses points.
    pub fn max_radius(&self) -> f64 {
        self.max_radius
    }

    /// The model of a camera's raw images (`image_raw`): K and D.
    pub fn from_camera_info(info: &CameraInfo) -> Result<Self, CameraError> {
        Self::from_info(info, false)
    }

    /// The model of a camera's rectified images (`image_rect`, `image_rect_color`): P, no
    /// distortion (the CameraInfo convention; image_geometry's `projectPixelTo3dRay` does it).
    pub fn from_camera_info_rectified(info: &CameraInfo) -> Result<Self, CameraError> {
        Self::from_info(info, true)
    }

    fn from_info(info: &CameraInfo, rectified: bool) -> Result<Self, CameraError> {
        if info.width == 0 || info.height == 0 {
            return Err(CameraError::ZeroSize { width: info.width, height: info.height });
        }
        // P matters only to rectified images (a raw CameraInfo with a broken P is still usable).
        if !info.k.iter().chain(&info.d).all(|v| v.is_finite()) || (rectified && !info.p.iter().chain(&info.r).all(|v| v.is_finite())) {
            return Err(CameraError::NonFinite);
        }
        let (matrix, fx, skew, cx, fy, cy) = if rectified {
            let p = &info.p;
            if p[3] != 0.0 || p[7] != 0.0 {
                return Err(CameraError::StereoTranslation { tx: p[3], ty: p[7] });
            }
            // R rotates the camera frame onto the rectified image plane (a stereo pair's left
            // camera has R ≠ I and Tx 0): P alone would project off by that rotation.
            let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            if info.r.iter().zip(identity).any(|(a, b)| (a - b).abs() > 1e-9) {
                return Err(CameraError::RectificationRotation);
            }
            ("P", p[0], p[1], p[2], p[5], p[6])
        } else {
            ("K", info.k[0], info.k[1], info.k[2], info.k[4], info.k[5])
        };
        if !(fx > 0.0 && fy > 0.0) {
            return Err(CameraError::BadFocal { matrix, fx, fy });
        }
        let distortion = if rectified { Distortion::None } else { distortion_of(info)? };
        // Binning and ROI as image_geometry applies them: binning 0 is 1; an all-zero ROI is
        // the full image; K moves by the ROI's offset and scales by the binning.
        let roi = &info.roi;
        let (x0, y0, rw, rh) = if roi.x_offset == 0 && roi.y_offset == 0 && roi.width == 0 && roi.height == 0 {
            (0, 0, info.width, info.height)
        } else {
            (roi.x_offset, roi.y_offset, roi.width, roi.height)
        };
        if rw == 0 || rh == 0 || x0 as u64 + rw as u64 > info.width as u64 || y0 as u64 + rh as u64 > info.height as u64 {
            return Err(CameraError::BadRoi { x: roi.x_offset, y: roi.y_offset, w: roi.width, h: roi.height, width: info.width, height: info.height });
        }
        let (bx, by) = (info.binning_x.max(1), info.binning_y.max(1));
        let (width, height) = (rw / bx, rh / by);
        if width == 0 || height == 0 {
            return Err(CameraError::BadBinning { bx, by, w: rw, h: rh });
        }
        let (sx, sy) = (1.0 / bx as f64, 1.0 / by as f64);
        let model = CameraModel {
            width,
            height,
            fx: fx * sx,
            fy: fy * sy,
            cx: (cx - x0 as f64) * sx,
            cy: (cy - y0 as f64) * sy,
            skew: skew * sx,
            distortion: Distortion::None,
            max_radius: f64::INFINITY,
        };
        Ok(model.with_distortion(distortion))
    }

    /// A CameraInfo for this model (R identity, P = K for an undistorted camera).
    pub fn to_camera_info(&self, header: Header) -> CameraInfo {
        let (model, d) = match &self.distortion {
            Distortion::None => ("plumb_bob", vec![0.0; 5]),
            Distortion::PlumbBob(c) if c[5..].iter().all(|v| *v == 0.0) => ("plumb_bob", c[..5].to_vec()),
            Distortion::PlumbBob(c) if c[8..].iter().all(|v| *v == 0.0) => ("rational_polynomial", c[..8].to_vec()),
            Distortion::PlumbBob(c) => ("rational_polynomial", c.to_vec()),
            Distortion::Equidistant(c) => ("equidistant", c.to_vec()),
        };
        CameraInfo {
            header,
            height: self.height,
            width: self.width,
            distortion_model: model.into(),
            d,
            k: [self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [self.fx, self.skew, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// Distorts normalized image coordinates (x/z, y/z) — OpenCV's projectPoints.
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        distort(&self.distortion, x, y)
    }

    /// Projects a point in the optical frame to continuous pixel coordinates; `None` when it
    /// is not in front of the camera (z ≤ `min_depth`) or lies beyond the radius the lens
    /// model maps one to one (outside the camera's view).
    #[inline]
    pub fn project(&self, p: [f64; 3], min_depth: f64) -> Option<(f64, f64)> {
        if !(p[2] > min_depth) {
            return None;
        }
        let (x, y) = (p[0] / p[2], p[1] / p[2]);
        if !(x * x + y * y <= self.max_radius * self.max_radius) {
            return None;
        }
        let (xd, yd) = self.distort(x, y);
        Some((self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy))
    }

    /// The distorted normalized coordinates of a continuous pixel coordinate (K inverted).
    #[inline]
    pub fn normalized(&self, u: f64, v: f64) -> (f64, f64) {
        let yd = (v - self.cy) / self.fy;
        ((u - self.cx - self.skew * yd) / self.fx, yd)
    }

    /// The pixel a continuous coordinate falls in, if inside the image.
    #[inline]
    pub fn pixel_of(&self, u: f64, v: f64) -> Option<(u32, u32)> {
        // u + 0.5 >= 0 here, so truncation is floor (and much cheaper than a libm call).
        let (x, y) = (u + 0.5, v + 0.5);
        if !(x >= 0.0 && y >= 0.0 && x < self.width as f64 && y < self.height as f64) {
            return None;
        }
        Some((x as u32, y as u32))
    }

    /// The viewing ray (unnormalized, z = 1) through a pixel of an undistorted camera.
    pub fn ray_through_pixel(&self, u: f64, v: f64) -> [f64; 3] {
        let (x, y) = self.normalized(u, v);
        [x, y, 1.0]
    }
}

fn distortion_of(info: &CameraInfo) -> Result<Distortion, CameraError> {
    let d = &info.d;
    let all_zero = d.iter().all(|v| *v == 0.0);
    let need = |expected: &[usize]| {
        if expected.contains(&d.len()) {
            Ok(())
        } else {
            let expected = expected.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(" or ");
            Err(CameraError::WrongCoefficientCount { model: info.distortion_model.clone(), expected, actual: d.len() })
        }
    };
    Ok(match info.distortion_model.as_str() {
        // An empty model with no coefficients (or zeros) is an undistorted camera; with
        // coefficients, image_geometry calls it unknown.
        "" if all_zero => Distortion::None,
        "" => return Err(CameraError::NoModel),
        "plumb_bob" | "rational_polynomial" => {
            if all_zero {
                return Ok(Distortion::None);
            }
            if info.distortion_model == "rational_polynomial" { need(&[8, 12, 14])? } else { need(&[5, 4, 8])? }
            if d.len() == 14 && (d[12] != 0.0 || d[13] != 0.0) {
                return Err(CameraError::Tilted);
            }
            let mut c = [0.0; 12];
            c[..d.len().min(12)].copy_from_slice(&d[..d.len().min(12)]);
            Distortion::PlumbBob(c)
        }
        "equidistant" | "fisheye" => {
            need(&[4])?;
            Distortion::Equidistant([d[0], d[1], d[2], d[3]])
        }
        other => return Err(CameraError::UnsupportedModel(other.to_string())),
    })
}

#[inline]
fn distort(distortion: &Distortion, x: f64, y: f64) -> (f64, f64) {
    match distortion {
        Distortion::None => (x, y),
        Distortion::PlumbBob([k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4]) => {
            let r2 = x * x + y * y;
            let r4 = r2 * r2;
            let r6 = r4 * r2;
            let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
            (
                x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r4,
                y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r4,
            )
        }
        Distortion::Equidistant([k1, k2, k3, k4]) => {
            let r = (x * x + y * y).sqrt();
            if r < 1e-12 {
                return (x, y);
            }
            let theta = r.atan();
            let t2 = theta * theta;
            let theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))));
            let s = theta_d / r;
            (x * s, y * s)
        }
    }
}

/// The largest undistorted radius up to which the distorted radius keeps growing (the
/// radial part; the tangential and thin-prism terms are small where lenses are calibrated),
/// sampled every 0.045° off axis up to 89.5°: beyond it the polynomial turns back.
fn monotonic_radius(distortion: &Distortion) -> f64 {
    if matches!(distortion, Distortion::None) {
        return f64::INFINITY;
    }
    let radial_only = match distortion {
        Distortion::PlumbBob(c) => {
            let mut c = *c;
            c[2] = 0.0;
            c[3] = 0.0;
            c[8..].fill(0.0);
            Distortion::PlumbBob(c)
        }
        d => d.clone(),
    };
    let distorted_radius = |r: f64| distort(&radial_only, r, 0.0).0;
    const STEPS: usize = 2000;
    let max_angle = MAX_RADIUS_CAP.atan();
    let mut last = (0.0, 0.0);
    for i in 1..=STEPS {
        let r = (max_angle * i as f64 / STEPS as f64).tan();
        let rd = distorted_radius(r);
        if !(rd.is_finite() && rd > last.1) {
            return last.0;
        }
        last = (r, rd);
    }
    last.0
}
