//! Camera model from `sensor_msgs/CameraInfo`: intrinsics K and distortion D
//! (`plumb_bob` / `rational_polynomial`, or `equidistant` fisheye), projecting points in the
//! optical frame (z forward, x right, y down) to pixels. Pixel centres sit at integer
//! coordinates, as in ROS and OpenCV.

use crate::msgs::{CameraInfo, Header, RegionOfInterest};

#[derive(Debug, Clone, PartialEq)]
pub enum Distortion {
    None,
    /// k1, k2, p1, p2, k3, and for `rational_polynomial` k4, k5, k6.
    PlumbBob([f64; 8]),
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
    pub distortion: Distortion,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    #[error("CameraInfo has a zero image size ({width}x{height})")]
    ZeroSize { width: u32, height: u32 },
    #[error("CameraInfo K has a non-positive or non-finite focal length (fx {fx}, fy {fy})")]
    BadFocal { fx: f64, fy: f64 },
    #[error("CameraInfo distortion model '{0}' is not supported (plumb_bob, rational_polynomial, equidistant)")]
    UnsupportedModel(String),
    #[error("CameraInfo distortion '{model}' needs {expected} coefficients, D has {actual}")]
    WrongCoefficientCount { model: String, expected: usize, actual: usize },
    #[error("CameraInfo has a non-finite value in K or D")]
    NonFinite,
}

impl CameraModel {
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraModel { width, height, fx, fy, cx, cy, distortion: Distortion::None }
    }

    pub fn from_camera_info(info: &CameraInfo) -> Result<Self, CameraError> {
        if info.width == 0 || info.height == 0 {
            return Err(CameraError::ZeroSize { width: info.width, height: info.height });
        }
        if !info.k.iter().chain(&info.d).all(|v| v.is_finite()) {
            return Err(CameraError::NonFinite);
        }
        let (fx, fy, cx, cy) = (info.k[0], info.k[4], info.k[2], info.k[5]);
        if fx <= 0.0 || fy <= 0.0 {
            return Err(CameraError::BadFocal { fx, fy });
        }
        let d = &info.d;
        let need = |expected: &[usize]| {
            if expected.contains(&d.len()) {
                Ok(())
            } else {
                Err(CameraError::WrongCoefficientCount { model: info.distortion_model.clone(), expected: expected[0], actual: d.len() })
            }
        };
        let distortion = match info.distortion_model.as_str() {
            "plumb_bob" | "rational_polynomial" | "" => {
                if d.iter().all(|v| *v == 0.0) {
                    Distortion::None
                } else {
                    if info.distortion_model == "rational_polynomial" { need(&[8, 12, 14])? } else { need(&[5, 4, 8])? }
                    let mut c = [0.0; 8];
                    c[..d.len().min(8)].copy_from_slice(&d[..d.len().min(8)]);
                    Distortion::PlumbBob(c)
                }
            }
            "equidistant" | "fisheye" => {
                need(&[4])?;
                Distortion::Equidistant([d[0], d[1], d[2], d[3]])
            }
            other => return Err(CameraError::UnsupportedModel(other.to_string())),
        };
        Ok(CameraModel { width: info.width, height: info.height, fx, fy, cx, cy, distortion })
    }

    /// A CameraInfo for this model (R identity, P = K for an undistorted camera).
    pub fn to_camera_info(&self, header: Header) -> CameraInfo {
        let (model, d) = match &self.distortion {
            Distortion::None => ("plumb_bob", vec![0.0; 5]),
            Distortion::PlumbBob(c) => ("plumb_bob", c[..5].to_vec()),
            Distortion::Equidistant(c) => ("equidistant", c.to_vec()),
        };
        CameraInfo {
            header,
            height: self.height,
            width: self.width,
            distortion_model: model.into(),
            d,
            k: [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            binning_x: 0,
            binning_y: 0,
            roi: RegionOfInterest::default(),
        }
    }

    /// Distorts normalized image coordinates (x/z, y/z) — OpenCV's projectPoints.
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match &self.distortion {
            Distortion::None => (x, y),
            Distortion::PlumbBob([k1, k2, p1, p2, k3, k4, k5, k6]) => {
                let r2 = x * x + y * y;
                let r4 = r2 * r2;
                let r6 = r4 * r2;
                let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
                (
                    x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
                    y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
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

    /// Projects a point in the optical frame to continuous pixel coordinates; `None` when it
    /// is not in front of the camera (z ≤ `min_depth`).
    #[inline]
    pub fn project(&self, p: [f64; 3], min_depth: f64) -> Option<(f64, f64)> {
        if !(p[2] > min_depth) {
            return None;
        }
        let (xd, yd) = self.distort(p[0] / p[2], p[1] / p[2]);
        Some((self.fx * xd + self.cx, self.fy * yd + self.cy))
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
        [(u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0]
    }
}
