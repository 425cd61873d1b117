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
    /// The parameter table's defaults (`colorize.*`).
    fn default() -> Self {
        crate::params::Params::default().colorize.to_colorize()
    }
}

/// Coloured points in the camera optical frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColoredPoints {
    pub xyz: Vec<[f32; 3]>,
    pub rgb: Vec<[u8; 3]>,
    /// Index of each point in the input.
    pub source_index: Vec<u32>,
    /// The points inside the image that the occlusion test hid (camera frame, no colour):
    /// surfaces the Lidar sees past the camera's nearer ones. A detector trained with them
    /// takes them too (`hidden_points_rgb` in its config).
    pub hidden_xyz: Vec<[f32; 3]>,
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
    #[error("image is {image_w}x{image_h} but CameraInfo says {camera_w}x{camera_h} (its width x height, its ROI's divided by its binning when set)")]
    SizeMismatch {
        image_w: u32,
        image_h: u32,
        camera_w: u32,
        camera_h: u32,
    },
    #[error("colorize parameter zbuffer_cell_px must be at least 1")]
    ZeroCell,
}

/// A projected point: its index, z-buffer cell, pixel offset and camera-frame position.
struct Projected {
    index: u32,
    cell: u32,
    pixel: u32,
    xyz: [f32; 3],
}

/// Colorization with its scratch buffers kept between scans (a fresh 1280x720 z-buffer per
/// scan would cost more in page faults than the arithmetic).
#[derive(Default)]
pub struct Colorizer {
    zbuf: Vec<f32>,
    limit: Vec<f32>,
    projected: Vec<Projected>,
}

/// Colours `points` (Lidar frame) from `image`, given `T_camera_lidar`.
pub fn colorize(
    points: &[[f32; 3]],
    t_camera_lidar: &Iso,
    camera: &CameraModel,
    image: &RgbImage,
    params: &ColorizeParams,
) -> Result<(ColoredPoints, ColorizeStats), ColorizeError> {
    Colorizer::default().run(points, t_camera_lidar, camera, image, params)
}

impl Colorizer {
    /// Same as [`colorize`], reusing this colorizer's buffers.
    pub fn run(
        &mut self,
        points: &[[f32; 3]],
        t_camera_lidar: &Iso,
        camera: &CameraModel,
        image: &RgbImage,
        params: &ColorizeParams,
    ) -> Result<(ColoredPoints, ColorizeStats), ColorizeError> {
        let mut out = ColoredPoints::default();
        let stats = self.run_into(points, t_camera_lidar, camera, image, params, &mut out)?;
        Ok((out, stats))
    }

    /// Same as [`Colorizer::run`], writing into `out` (cleared first) to reuse its memory.
    pub fn run_into(
        &mut self,
        points: &[[f32; 3]],
        t_camera_lidar: &Iso,
        camera: &CameraModel,
        image: &RgbImage,
        params: &ColorizeParams,
        out: &mut ColoredPoints,
    ) -> Result<ColorizeStats, ColorizeError> {
        if image.width != camera.width || image.height != camera.height {
            return Err(ColorizeError::SizeMismatch {
                image_w: image.width,
                image_h: image.height,
                camera_w: camera.width,
                camera_h: camera.height,
            });
        }
        if params.zbuffer_cell_px == 0 {
            return Err(ColorizeError::ZeroCell);
        }
        let mut stats = ColorizeStats {
            input: points.len(),
            ..Default::default()
        };
        let r = t_camera_lidar.rotation.to_rotation_matrix().into_inner().cast::<f32>();
        let t = t_camera_lidar.translation.vector.cast::<f32>();

        // Pass 1: transform, project, and fill the z-buffer. Each point keeps its cell and pixel
        // offsets so pass 2 does no division.
        let cell = params.zbuffer_cell_px;
        let inv_cell = 1.0 / cell as f64;
        let (cells_x, cells_y) = (camera.width.div_ceil(cell) as usize, camera.height.div_ceil(cell) as usize);
        let Colorizer { zbuf, limit, projected } = self;
        zbuf.clear();
        zbuf.resize(cells_x * cells_y, f32::INFINITY);
        projected.clear();
        projected.reserve(points.len());
        // Pinhole cameras (the common case) project in f32 with one division per point.
        let pinhole = matches!(camera.distortion, Distortion::None);
        let (fx, fy, ppx, ppy, skew) = (camera.fx as f32, camera.fy as f32, camera.cx as f32, camera.cy as f32, camera.skew as f32);
        let (w, h) = (camera.width as f32, camera.height as f32);
        let min_depth = params.min_depth_m as f32;
        let inv_cell = inv_cell as f32;
        // Blocks of points: a branch-free transform-and-project loop the compiler vectorizes,
        // then the bookkeeping per point.
        const BLOCK: usize = 256;
        let m = [r[(0, 0)], r[(0, 1)], r[(0, 2)], r[(1, 0)], r[(1, 1)], r[(1, 2)], r[(2, 0)], r[(2, 1)], r[(2, 2)]];
        let (mut xs, mut ys, mut zs, mut us, mut vs) = ([0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK]);
        for (b, block) in points.chunks(BLOCK).enumerate() {
            for (k, p) in block.iter().enumerate() {
                let x = m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + t.x;
                let y = m[3] * p[0] + m[4] * p[1] + m[5] * p[2] + t.y;
                let z = m[6] * p[0] + m[7] * p[1] + m[8] * p[2] + t.z;
                let inv_z = 1.0 / z;
                // Continuous pixel coordinates shifted by half a pixel: truncation gives the pixel.
                xs[k] = x;
                ys[k] = y;
                zs[k] = z;
                us[k] = (fx * x + skew * y) * inv_z + ppx + 0.5;
                vs[k] = fy * y * inv_z + ppy + 0.5;
            }
            for k in 0..block.len() {
                let (x, y, z) = (xs[k], ys[k], zs[k]);
                if !(z > min_depth) {
                    stats.behind += 1;
                    continue;
                }
                let (u, v) = if pinhole {
                    (us[k], vs[k])
                } else {
                    let (u, v) = camera.project([x as f64, y as f64, z as f64], 0.0).unwrap_or((-1.0, -1.0));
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
                let zc = &mut zbuf[cell_index];
                if z < *zc {
                    *zc = z;
                }
                projected.push(Projected {
                    index: (b * BLOCK + k) as u32,
                    cell: cell_index as u32,
                    pixel: py * camera.width + px,
                    xyz: [x, y, z],
                });
            }
        }

        // The depth a point may have at most in each cell: the nearest depth over the 3x3 cell
        // neighbourhood plus the tolerance, computed once per cell rather than per point.
        let (tol, ratio) = (params.depth_tolerance_m as f32, params.depth_tolerance_ratio as f32);
        limit.clear();
        limit.resize(zbuf.len(), f32::INFINITY);
        if params.occlusion_test {
            // Separable 3x3 min filter: along rows into `limit`, then along columns back.
            let min3 = |a: f32, b: f32, c: f32| {
                if a < b {
                    if a < c {
                        a
                    } else {
                        c
                    }
                } else if b < c {
                    b
                } else {
                    c
                }
            };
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
                    let next = if y + 1 < cells_y {
                        limit[(y + 1) * cells_x + x]
                    } else {
                        f32::INFINITY
                    };
                    let nearest = min3(prev, here, next);
                    zbuf[y * cells_x + x] = nearest + tol + ratio * nearest;
                    prev = here;
                }
            }
            std::mem::swap(zbuf, limit);
        }

        // Pass 2: keep the points no nearer surface hides, and colour them.
        out.xyz.clear();
        out.rgb.clear();
        out.source_index.clear();
        out.hidden_xyz.clear();
        out.xyz.reserve(projected.len());
        out.rgb.reserve(projected.len());
        out.source_index.reserve(projected.len());
        for p in projected.iter() {
            if p.xyz[2] > limit[p.cell as usize] {
                stats.occluded += 1;
                out.hidden_xyz.push(p.xyz);
                continue;
            }
            let o = p.pixel as usize * 3;
            out.xyz.push(p.xyz);
            out.rgb.push([image.data[o], image.data[o + 1], image.data[o + 2]]);
            out.source_index.push(p.index);
        }
        stats.colored = out.xyz.len();
        Ok(stats)
    }
}

/// Consecutive scans from one sensor pose, merged for one detection: their Lidar returns
/// (Lidar frame) and coloured points, each `source_index` counting into the merged returns.
#[derive(Debug, Clone, Default)]
pub struct ScanWindow {
    pub lidar: Vec<[f32; 3]>,
    pub colored: ColoredPoints,
    pub scans: usize,
}

impl ScanWindow {
    pub fn add(&mut self, lidar: &[[f32; 3]], colored: ColoredPoints) {
        let offset = self.lidar.len() as u32;
        self.lidar.extend_from_slice(lidar);
        self.colored.xyz.extend(colored.xyz);
        self.colored.rgb.extend(colored.rgb);
        self.colored.source_index.extend(colored.source_index.into_iter().map(|i| i + offset));
        self.colored.hidden_xyz.extend(colored.hidden_xyz);
        self.scans += 1;
    }

    /// The merged returns and coloured points; the window starts again empty.
    pub fn take(&mut self) -> (Vec<[f32; 3]>, ColoredPoints) {
        let w = std::mem::take(self);
        (w.lidar, w.colored)
    }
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
