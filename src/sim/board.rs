//! An analytic two-plane scene for checking colorization: a small red board in front of a
//! blue checkered wall, seen by a camera and by a Lidar offset sideways from it, so the
//! Lidar sees parts of the wall that the board hides from the camera (parallax). Surfaces
//! are rays against planes, so which surface every point and pixel shows is known exactly.

use crate::geometry::Iso;
use crate::sensor::camera::CameraModel;
use crate::sensor::image::RgbImage;

/// Which surface a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    Board,
    Wall,
}

#[derive(Debug, Clone)]
pub struct BoardScene {
    /// Board centre x in the camera frame (m); the board spans ±`board_half` in x and y.
    pub board_x: f64,
    pub board_half: f64,
    pub board_z: f64,
    pub wall_z: f64,
    /// Lidar origin in the camera frame (m).
    pub lidar_offset: [f64; 3],
    pub camera: CameraModel,
}

impl BoardScene {
    pub fn new(width: u32, height: u32) -> Self {
        let f = width as f64 * 0.7;
        BoardScene {
            board_x: 0.0,
            board_half: 0.2,
            board_z: 1.0,
            wall_z: 2.0,
            lidar_offset: [-0.12, 0.03, 0.0],
            camera: CameraModel::pinhole(width, height, f, f, (width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0),
        }
    }

    /// `T_camera_lidar` (axes aligned, offset only).
    pub fn t_camera_lidar(&self) -> Iso {
        Iso::translation(self.lidar_offset[0], self.lidar_offset[1], self.lidar_offset[2])
    }

    /// Nearest hit of the ray `o + t d` (camera frame), t > 0.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3]) -> Option<(Surface, [f64; 3])> {
        if d[2] <= 0.0 {
            return None;
        }
        let at = |z: f64| {
            let t = (z - o[2]) / d[2];
            [o[0] + t * d[0], o[1] + t * d[1], z]
        };
        let b = at(self.board_z);
        if (b[0] - self.board_x).abs() <= self.board_half && b[1].abs() <= self.board_half {
            return Some((Surface::Board, b));
        }
        Some((Surface::Wall, at(self.wall_z)))
    }

    /// The colour of a surface point: the board is red, the wall a checker of two blues.
    pub fn colour(surface: Surface, p: [f64; 3]) -> [u8; 3] {
        match surface {
            Surface::Board => [220, 30, 30],
            Surface::Wall => {
                let checker = ((p[0] / 0.1).floor() as i64 + (p[1] / 0.1).floor() as i64).rem_euclid(2);
                if checker == 0 { [20, 40, 200] } else { [60, 90, 160] }
            }
        }
    }

    /// Renders the camera image: each pixel shows the surface its centre ray hits.
    pub fn render(&self) -> RgbImage {
        let mut img = RgbImage::new(self.camera.width, self.camera.height);
        for y in 0..self.camera.height {
            for x in 0..self.camera.width {
                let d = self.camera.ray_through_pixel(x as f64, y as f64);
                if let Some((s, p)) = self.cast([0.0; 3], d) {
                    img.set_pixel(x, y, Self::colour(s, p));
                }
            }
        }
        img
    }

    /// A Lidar raster of `cols x rows` rays over ±`half_fov` (rad) in both directions, in the
    /// Lidar frame, with the surface each point lies on.
    pub fn lidar_scan(&self, cols: usize, rows: usize, half_fov_x: f64, half_fov_y: f64) -> (Vec<[f32; 3]>, Vec<Surface>) {
        let mut points = Vec::with_capacity(cols * rows);
        let mut surfaces = Vec::with_capacity(cols * rows);
        let o = self.lidar_offset;
        for r in 0..rows {
            for c in 0..cols {
                let ax = -half_fov_x + 2.0 * half_fov_x * (c as f64 + 0.5) / cols as f64;
                let ay = -half_fov_y + 2.0 * half_fov_y * (r as f64 + 0.5) / rows as f64;
                let d = [ax.tan(), ay.tan(), 1.0];
                if let Some((s, p)) = self.cast(o, d) {
                    points.push([(p[0] - o[0]) as f32, (p[1] - o[1]) as f32, (p[2] - o[2]) as f32]);
                    surfaces.push(s);
                }
            }
        }
        (points, surfaces)
    }

    /// Whether the camera sees the point `p` (camera frame) on `surface`.
    pub fn camera_sees(&self, p: [f64; 3], surface: Surface) -> bool {
        let d = [p[0] / p[2], p[1] / p[2], 1.0];
        matches!(self.cast([0.0; 3], d), Some((s, _)) if s == surface)
    }
}
