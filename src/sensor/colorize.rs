//! Colorization (paper section 5.1): Lidar points take the colour of the camera pixel they
//! project to, unless the camera cannot see them.
//!
//! Lidar and camera sit a few centimetres apart, so the Lidar sees surfaces the camera does
//! not (parallax): a point behind a leaf, as seen from the camera, projects onto the leaf's
//! pixels and would take the leaf's green. A coarse z-buffer of all projected points (cells
//! of `zbuffer_cell_px` pixels, min depth per cell) catches this: a point whose depth exceeds
//! the nearest depth in its 3x3 cell neighbourhood by more than the tolerance is hidden.
//! The neighbourhood bridges the gaps between Lidar samples on the nearer surface.

use crate::geometry::Iso;
use crate::sensor::camera::{CameraModel, Distortion};
use crate::sensor::image::RgbImage;

#[derive(Debug, Clone, PartialEq)]
pub struct ColorizeParams {
    /// Points nearer than this along the optical axis are dropped as behind the camera (m).
    pub min_depth_m: f64,
    /// Absolute depth tolerance of the occlusion test (m).
    pub depth_tolerance_m: f64,
    /// Depth tolerance growing with range (fraction of the nearer depth).
    pub depth_tolerance_ratio: f64,
    /// Z-buffer cell size in pixels: about the spacing of projected Lidar points.
    pub zbuffer_cell_px: u32,
    /// Whether to run the occlusion test at all.
    pub occlusion_test: bool,
}

impl Default for ColorizeParams {
    fn default() -> Self {
        ColorizeParams { min_depth_m: 0.05, depth_tolerance_m: 0.03, depth_tolerance_ratio: 0.02, zbuffer_cell_px: 6, occlusion_test: true }
    }
}

/// Coloured points in the camera optical frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColoredPoints {
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[u8; 3]>,
    /// Index of each point in the input.
    pub source_index: Vec<u32>,
}

/// Where the input points went. `input = colored + behind + outside + occluded`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ColorizeStats {
    pub input: usize,
    pub colored: usize,
    pub behind: usize,
    pub outside: usize,
    pub occluded: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ColorizeError {
    #[error("image is {image_w}x{image_h} but CameraInfo says {camera_w}x{camera_h}")]
    SizeMismatch { image_w: u32, image_h: u32, camera_w: u32, camera_h: u32 },
    #[error("colorize parameter zbuffer_cell_px must be at least 1")]
    ZeroCell,
}

/// Colours `points` (Lidar frame) from `image`, given `T_camera_lidar`.
pub fn colorize(
    points: &[[f32; 3]],
    t_camera_lidar: &Iso,
    camera: &CameraModel,
    image: &RgbImage,
    params: &ColorizeParams,
) -> Result<(ColoredPoints, ColorizeStats), ColorizeError> {
    if image.width != camera.width || image.height != camera.height {
        return Err(ColorizeError::SizeMismatch { image_w: image.width, image_h: image.height, camera_w: camera.width, camera_h: camera.height });
    }
    if params.zbuffer_cell_px == 0 {
        return Err(ColorizeError::ZeroCell);
    }
    let mut stats = ColorizeStats { input: points.len(), ..Default::default() };
    let r = t_camera_lidar.rotation.to_rotation_matrix().into_inner().cast::<f32>();
    let t = t_camera_lidar.translation.vector.cast::<f32>();

    // Pass 1: transform, project, and fill the z-buffer. Each point keeps its cell and pixel
    // offsets so pass 2 does no division.
    struct Projected {
        index: u32,
        cell: u32,
        pixel: u32,
        xyz: [f32; 3],
    }
    let cell = params.zbuffer_cell_px;
    let inv_cell = 1.0 / cell as f64;
    let (cells_x, cells_y) = (camera.width.div_ceil(cell) as usize, camera.height.div_ceil(cell) as usize);
    let mut zbuf = vec![f32::INFINITY; cells_x * cells_y];
    let mut projected = Vec::with_capacity(points.len());
    // Pinhole cameras (the common case) project in f32 with one division per point.
    let pinhole = matches!(camera.distortion, Distortion::None);
    let (fx, fy, ppx, ppy) = (camera.fx as f32, camera.fy as f32, camera.cx as f32, camera.cy as f32);
    let (w, h) = (camera.width as f32, camera.height as f32);
    let min_depth = params.min_depth_m as f32;
    let inv_cell = inv_cell as f32;
    for (i, p) in points.iter().enumerate() {
        let c = r * nalgebra::Vector3::new(p[0], p[1], p[2]) + t;
        if !(c.z > min_depth) {
            stats.behind += 1;
            continue;
        }
        // Continuous pixel coordinates shifted by half a pixel, so truncation gives the pixel.
        let (u, v) = if pinhole {
            let inv_z = 1.0 / c.z;
            (fx * c.x * inv_z + ppx + 0.5, fy * c.y * inv_z + ppy + 0.5)
        } else {
            let (u, v) = camera.project([c.x as f64, c.y as f64, c.z as f64], 0.0).unwrap_or((-1.0, -1.0));
            (u as f32 + 0.5, v as f32 + 0.5)
        };
        if !(u >= 0.0 && v >= 0.0 && u < w && v < h) {
            stats.outside += 1;
            continue;
        }
        let (px, py) = ((u as u32).min(camera.width - 1), (v as u32).min(camera.height - 1));
        let cx = ((u * inv_cell) as usize).min(cells_x - 1);
        let cy = ((v * inv_cell) as usize).min(cells_y - 1);
        let cell_index = cy * cells_x + cx;
        let z = &mut zbuf[cell_index];
        if c.z < *z {
            *z = c.z;
        }
        projected.push(Projected {
            index: i as u32,
            cell: cell_index as u32,
            pixel: py * camera.width + px,
            xyz: [c.x, c.y, c.z],
        });
    }

    // The depth a point may have at most in each cell: the nearest depth over the 3x3 cell
    // neighbourhood plus the tolerance, computed once per cell rather than per point.
    let (tol, ratio) = (params.depth_tolerance_m as f32, params.depth_tolerance_ratio as f32);
    let mut limit = vec![f32::INFINITY; zbuf.len()];
    if params.occlusion_test {
        // Separable 3x3 min filter: along rows into `limit`, then along columns back.
        let min3 = |a: f32, b: f32, c: f32| if a < b { if a < c { a } else { c } } else if b < c { b } else { c };
        for y in 0..cells_y {
            let row = &zbuf[y * cells_x..(y + 1) * cells_x];
            let out = &mut limit[y * cells_x..(y + 1) * cells_x];
            for x in 0..cells_x {
                let left = if x > 0 { row[x - 1] } else { f32::INFINITY };
                let right = if x + 1 < cells_x { row[x + 1] } else { f32::INFINITY };
                out[x] = min3(left, row[x], right);
            }
        }
        for x in 0..cells_x {
            let mut prev = f32::INFINITY;
            for y in 0..cells_y {
                let here = limit[y * cells_x + x];
                let next = if y + 1 < cells_y { limit[(y + 1) * cells_x + x] } else { f32::INFINITY };
                let nearest = min3(prev, here, next);
                zbuf[y * cells_x + x] = nearest + tol + ratio * nearest;
                prev = here;
            }
        }
        std::mem::swap(&mut zbuf, &mut limit);
    }

    // Pass 2: keep the points no nearer surface hides, and colour them.
    let mut out = ColoredPoints {
        xyz: Vec::with_capacity(projected.len()),
        rgb: Vec::with_capacity(projected.len()),
        source_index: Vec::with_capacity(projected.len()),
    };
    for p in &projected {
        if p.xyz[2] > limit[p.cell as usize] {
            stats.occluded += 1;
            continue;
        }
        let o = p.pixel as usize * 3;
        out.xyz.push(p.xyz);
        out.rgb.push([image.data[o], image.data[o + 1], image.data[o + 2]]);
        out.source_index.push(p.index);
    }
    stats.colored = out.xyz.len();
    Ok((out, stats))
}

/// Transforms points by `T_target_source` (e.g. camera frame to `base_link`).
pub fn transform_points(points: &[[f32; 3]], t_target_source: &Iso) -> Vec<[f32; 3]> {
    let r = t_target_source.rotation.to_rotation_matrix().into_inner();
    let t = t_target_source.translation.vector;
    points
        .iter()
        .map(|p| {
            let q = r * nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + t;
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}
