//! Simulated sensors by ray casting: an RGB camera (pinhole, optional distortion, Lambert
//! shading) and a Lidar (Livox-like rosette or raster), plus the exact ground truth of
//! every apple in a scan. Parallel over rays with rayon.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::scene::{AppleVariety, Scene};
use super::world::{Hit, Kind};
use crate::sensor::camera::CameraModel;
use crate::sensor::image::RgbImage;

/// Lidar settings; `ff3d sim --scene` may set any of them under `"lidar"`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// `rosette` (Livox-like, circular field of view) or `raster`.
    pub pattern: String,
    /// Points per scan (rays cast; misses and out-of-range returns are dropped).
    pub points: usize,
    /// Field of view (degrees): the rosette's diameter uses the first value; the raster
    /// spans both (horizontal, vertical).
    pub fov_deg: [f64; 2],
    pub max_range_m: f64,
    /// Range noise along the ray, standard deviation (m).
    pub range_noise_m: f64,
    /// The rosette's two prism rates, turns per scan. A Livox's prisms turn at incommensurable
    /// rates, so its pattern never repeats; the default [98.7025, -61] (since session 53; its
    /// ratio is within 0.003 % of φ, and its nearest fraction with a denominator under 61 is
    /// 89/55, so no part of a scan retraces another) covers the disc in one scan.
    /// The rates before it, [97.618034, -61] (96 + φ), have a ratio within 0.02 % of 8/5: one
    /// scan retraces a 13-petal rose about 12 times, leaving 27 % of the directions
    /// within 30° of the axis with no ray within 2° (19 % after three scans, none after ten).
    /// The shipped detector was trained on clouds of those rates.
    pub rosette_turns: [f64; 2],
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig { pattern: "rosette".into(), points: 140_000, fov_deg: [70.0, 60.0], max_range_m: 8.0, range_noise_m: 0.02, rosette_turns: [98.702_5, -61.0] }
    }
}

/// One Lidar scan in the Lidar frame (x forward, y left, z up).
pub struct LidarScan {
    pub points: Vec<[f32; 3]>,
    pub intensity: Vec<f32>,
    /// The primitive each point lies on (`None`: the ground).
    pub primitive: Vec<Option<u32>>,
}

/// Ray directions of one scan in the Lidar frame. `scan_index` shifts the rosette's phase
/// so successive scans cover new ground, as a Livox does.
pub fn lidar_directions(config: &LidarConfig, scan_index: u64) -> Result<Vec<Vector3<f64>>, String> {
    let n = config.points;
    let half = |deg: f64| (deg.to_radians() / 2.0).tan();
    match config.pattern.as_str() {
        "rosette" => {
            // Two counter-rotating prisms (Risley pair): the sum of two circular motions traces
            // petals; how much of the disc one scan covers depends on the rates' ratio (see
            // `rosette_turns`).
            let r = half(config.fov_deg[0]);
            let [f1, f2] = config.rosette_turns;
            let phase = scan_index as f64 * 0.618_033_988_7;
            Ok((0..n)
                .map(|k| {
                    let s = (k as f64 + 0.5) / n as f64 + phase;
                    let a = std::f64::consts::TAU * f1 * s;
                    let b = std::f64::consts::TAU * f2 * s;
                    let (y, z) = (0.5 * r * (a.cos() + b.cos()), 0.5 * r * (a.sin() + b.sin()));
                    Vector3::new(1.0, y, z)
                })
                .collect())
        }
        "raster" => {
            let (hx, hy) = (config.fov_deg[0].to_radians() / 2.0, config.fov_deg[1].to_radians() / 2.0);
            let cols = ((n as f64 * hx / hy).sqrt()).ceil().max(1.0) as usize;
            let rows = n.div_ceil(cols);
            Ok((0..rows * cols)
                .take(n)
                .map(|i| {
                    let (r, c) = (i / cols, i % cols);
                    let az = hx - 2.0 * hx * (c as f64 + 0.5) / cols as f64;
                    let el = hy - 2.0 * hy * (r as f64 + 0.5) / rows as f64;
                    Vector3::new(1.0, az.tan(), el.tan() / az.cos())
                })
                .collect())
        }
        other => Err(format!("lidar pattern must be 'rosette' or 'raster', got '{other}'")),
    }
}

/// Surface reflectivity at 905 nm, for the intensity channel.
fn reflectivity(kind: Option<Kind>) -> f32 {
    match kind {
        Some(Kind::Apple(_)) => 0.55,
        Some(Kind::Leaf { .. }) => 0.45,
        Some(Kind::Bark) | Some(Kind::Stem) => 0.3,
        Some(Kind::Wire) => 0.6,
        None => 0.2,
    }
}

/// Casts one scan from `t_base_lidar`. Noise is seeded from `noise_seed`.
pub fn lidar_scan(scene: &Scene, t_base_lidar: &Isometry3<f64>, config: &LidarConfig, scan_index: u64, noise_seed: u64) -> Result<LidarScan, String> {
    let dirs = lidar_directions(config, scan_index)?;
    let origin = Point3::from(t_base_lidar.translation.vector).cast::<f32>();
    let rot = t_base_lidar.rotation;
    let max = config.max_range_m as f32;
    let hits: Vec<Option<(Vector3<f64>, f32, Option<u32>)>> = dirs
        .par_chunks(4096)
        .enumerate()
        .flat_map_iter(|(chunk, ds)| {
            let mut rng = ChaCha8Rng::seed_from_u64(noise_seed ^ (chunk as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            ds.iter()
                .map(|d_lidar| {
                    let unit_dir = d_lidar.normalize();
                    let d = (rot * unit_dir).cast::<f32>();
                    let hit: Hit = scene.world.cast(origin, d, max)?;
                    let noise = gaussian(&mut rng) * config.range_noise_m;
                    let range = hit.t as f64 + noise;
                    if !(range > 0.0 && range <= config.max_range_m) {
                        return None;
                    }
                    let kind = hit.primitive.map(|i| scene.world.primitives[i as usize].kind);
                    let cos = hit.normal.dot(&d).abs();
                    let intensity = (255.0 * reflectivity(kind) * cos / (1.0 + 0.1 * hit.t)).clamp(0.0, 255.0);
                    Some((unit_dir * range, intensity, hit.primitive))
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let mut scan = LidarScan { points: Vec::with_capacity(hits.len()), intensity: Vec::with_capacity(hits.len()), primitive: Vec::with_capacity(hits.len()) };
    for (p, i, prim) in hits.into_iter().flatten() {
        scan.points.push([p.x as f32, p.y as f32, p.z as f32]);
        scan.intensity.push(i);
        scan.primitive.push(prim);
    }
    Ok(scan)
}

/// A standard normal sample (Box–Muller), from a seeded generator so scans are reproducible.
fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A deterministic value in [0, 1) per lattice point.
fn lattice(x: i64, y: i64, z: i64, seed: u32) -> f64 {
    let mut h = (x.wrapping_mul(73_856_093) ^ y.wrapping_mul(19_349_663) ^ z.wrapping_mul(83_492_791)) as u64 ^ seed as u64;
    h ^= h >> 33;
    h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
    h ^= h >> 33;
    (h % 10_000) as f64 / 10_000.0
}

/// Smooth value noise in [0, 1): lattice values blended trilinearly with a smoothstep.
fn hash_noise(p: Vector3<f64>, scale: f64, seed: u32) -> f64 {
    let q = p * scale;
    let (fx, fy, fz) = (q.x.floor(), q.y.floor(), q.z.floor());
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (tx, ty, tz) = (s(q.x - fx), s(q.y - fy), s(q.z - fz));
    let (x, y, z) = (fx as i64, fy as i64, fz as i64);
    let mut acc = 0.0;
    for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
        for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
            for (dz, wz) in [(0, 1.0 - tz), (1, tz)] {
                acc += wx * wy * wz * lattice(x + dx, y + dy, z + dz, seed);
            }
        }
    }
    acc
}

fn srgb_to_linear(c: u8) -> f64 {
    let v = c as f64 / 255.0;
    if v <= 0.04045 { v / 12.92 } else { ((v + 0.055) / 1.055).powf(2.4) }
}

fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// Albedo (linear 0..1) of a surface point.
fn albedo(scene: &Scene, hit: &Hit) -> [f64; 3] {
    let p = hit.point.cast::<f64>().coords;
    let kind = hit.primitive.map(|i| scene.world.primitives[i as usize].kind);
    match kind {
        Some(Kind::Apple(i)) => {
            let a = &scene.apples[i as usize];
            let n = hit.normal.cast::<f64>();
            let red = [0.62, 0.06, 0.05];
            let yellow_green = [0.55, 0.62, 0.16];
            let base = match a.variety {
                AppleVariety::Red => red,
                AppleVariety::YellowGreen => yellow_green,
                AppleVariety::Bicoloured => mix(yellow_green, red, ((n.dot(&a.blush) + 0.3) / 1.1).clamp(0.0, 1.0)),
            };
            // Speckle (lenticels) and vertical streaks.
            let speckle = hash_noise(p, 400.0, a.noise_seed);
            let streak = hash_noise(Vector3::new(p.x, p.y, p.z * 0.15), 150.0, a.noise_seed.wrapping_add(1));
            let k = 0.8 + 0.3 * streak + if speckle > 0.8 { 0.2 } else { 0.0 };
            [base[0] * k, base[1] * k, base[2] * k]
        }
        Some(Kind::Leaf { rgb }) => {
            let v = 0.85 + 0.3 * hash_noise(p, 60.0, 7);
            [srgb_to_linear(rgb[0]) * v, srgb_to_linear(rgb[1]) * v, srgb_to_linear(rgb[2]) * v]
        }
        Some(Kind::Bark) => {
            let v = 0.7 + 0.5 * hash_noise(Vector3::new(p.x * 4.0, p.y * 4.0, p.z * 0.5), 60.0, 3);
            [0.10 * v, 0.065 * v, 0.04 * v]
        }
        Some(Kind::Stem) => [0.12, 0.08, 0.03],
        Some(Kind::Wire) => [0.55, 0.55, 0.58],
        None => {
            let v = hash_noise(p, 12.0, 11);
            let fine = hash_noise(p, 90.0, 12);
            let c = mix([0.10, 0.08, 0.045], [0.06, 0.11, 0.035], v);
            [c[0] * (0.8 + 0.4 * fine), c[1] * (0.8 + 0.4 * fine), c[2] * (0.8 + 0.4 * fine)]
        }
    }
}

fn to_srgb(v: f64) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let s = if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
    (s * 255.0).round() as u8
}

/// The unit viewing ray in the camera frame through a pixel, undistorting if needed.
pub fn pixel_ray(camera: &CameraModel, u: f64, v: f64) -> Vector3<f64> {
    let (xd, yd) = camera.normalized(u, v);
    let (mut x, mut y) = (xd, yd);
    if !matches!(camera.distortion, crate::sensor::camera::Distortion::None) {
        // Fixed-point inversion of the distortion (converges for realistic coefficients).
        for _ in 0..30 {
            let (dx, dy) = camera.distort(x, y);
            x += xd - dx;
            y += yd - dy;
        }
    }
    Vector3::new(x, y, 1.0).normalize()
}

/// A rendered image plus, per pixel, which primitive it shows (`u32::MAX`: ground or sky).
pub struct Render {
    pub image: RgbImage,
    pub primitive: Vec<u32>,
}

pub const NO_PRIMITIVE: u32 = u32::MAX;

/// Renders the camera at `t_base_camera` (optical frame) with Lambert shading.
pub fn render(scene: &Scene, camera: &CameraModel, t_base_camera: &Isometry3<f64>, exposure: f64) -> Render {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let origin = Point3::from(t_base_camera.translation.vector).cast::<f32>();
    let rot = t_base_camera.rotation;
    let sun = Vector3::from(scene.config.sun_direction).normalize();
    let ambient = scene.config.ambient;
    let rows: Vec<(Vec<u8>, Vec<u32>)> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut rgb = Vec::with_capacity(w * 3);
            let mut ids = Vec::with_capacity(w);
            for x in 0..w {
                let d = (rot * pixel_ray(camera, x as f64, y as f64)).cast::<f32>();
                match scene.world.cast(origin, d, 30.0) {
                    Some(hit) => {
                        let n = hit.normal.cast::<f64>();
                        let leaf = matches!(hit.primitive.map(|i| scene.world.primitives[i as usize].kind), Some(Kind::Leaf { .. }));
                        // Leaves are thin: lit from either side, a little translucent.
                        let lambert = if leaf { n.dot(&sun).abs() * 0.9 } else { n.dot(&sun).max(0.0) };
                        let shade = (ambient + (1.0 - ambient) * lambert) * exposure;
                        let a = albedo(scene, &hit);
                        rgb.extend(a.iter().map(|c| to_srgb(c * shade)));
                        ids.push(hit.primitive.unwrap_or(NO_PRIMITIVE));
                    }
                    None => {
                        let up = (rot * pixel_ray(camera, x as f64, y as f64)).z;
                        rgb.extend(mix([0.55, 0.70, 0.92], [0.35, 0.55, 0.88], up.clamp(0.0, 1.0)).iter().map(|c| to_srgb(c * exposure)));
                        ids.push(NO_PRIMITIVE);
                    }
                }
            }
            (rgb, ids)
        })
        .collect();
    let mut image = RgbImage { width: camera.width, height: camera.height, data: Vec::with_capacity(w * h * 3) };
    let mut primitive = Vec::with_capacity(w * h);
    for (rgb, ids) in rows {
        image.data.extend(rgb);
        primitive.extend(ids);
    }
    Render { image, primitive }
}

/// Exact ground truth of one apple in one scan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AppleTruth {
    pub id: u32,
    pub centre_base: [f64; 3],
    pub centre_camera: [f64; 3],
    pub diameter: f64,
    /// Axis-aligned box in the camera frame: min and max corners.
    pub box_camera_min: [f64; 3],
    pub box_camera_max: [f64; 3],
    /// Pixels of the image the apple's sphere covers (occluders ignored).
    pub projected_pixels: u32,
    /// Of those, pixels where the apple itself is the nearest surface.
    pub visible_pixels: u32,
    /// 1 − visible / projected (1 when the apple projects to no pixel).
    pub occlusion: f64,
    pub visible: bool,
    pub lidar_points: u32,
}

/// Ray–sphere test of a unit ray from the origin (camera frame).
fn ray_hits_sphere(d: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> bool {
    let b = d.dot(c);
    b > 0.0 && c.norm_squared() - b * b <= r * r
}

/// Ground truth of every apple: pixel-exact occlusion from the render, Lidar point counts.
/// Lidar returns on each apple (indexed as `scene.apples`), from the primitive each return hit.
pub fn apple_lidar_counts(scene: &Scene, lidar_primitives: &[Option<u32>]) -> Vec<u32> {
    let mut counts = vec![0u32; scene.apples.len()];
    for prim in lidar_primitives.iter().flatten() {
        if let Kind::Apple(i) = scene.world.primitives[*prim as usize].kind {
            counts[i as usize] += 1;
        }
    }
    counts
}

pub fn ground_truth(scene: &Scene, camera: &CameraModel, t_base_camera: &Isometry3<f64>, render: &Render, lidar_primitives: &[Option<u32>]) -> Vec<AppleTruth> {
    let lidar_counts = apple_lidar_counts(scene, lidar_primitives);
    let apple_prim = scene.apple_primitives();
    let t_camera_base = t_base_camera.inverse();
    scene
        .apples
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let c = (t_camera_base * a.centre).coords;
            let r = a.radius;
            let (mut projected, mut visible) = (0u32, 0u32);
            if c.z > r {
                // Pixel bounding box of the sphere (generous, then exact per pixel).
                let reach = (c.z * c.z - r * r).max(1e-9).sqrt();
                let half_angle = (r / reach).atan() * 1.3 + 0.01;
                let centre_px = camera.project([c.x, c.y, c.z], 0.0);
                if let Some((u0, v0)) = centre_px {
                    let rad_px = (camera.fx.max(camera.fy) * half_angle.tan() * (1.0 + (c.x * c.x + c.y * c.y) / (c.z * c.z))).ceil() + 3.0;
                    let (x0, x1) = ((u0 - rad_px).floor().max(0.0) as i64, (u0 + rad_px).ceil().min(camera.width as f64 - 1.0) as i64);
                    let (y0, y1) = ((v0 - rad_px).floor().max(0.0) as i64, (v0 + rad_px).ceil().min(camera.height as f64 - 1.0) as i64);
                    for y in y0..=y1 {
                        for x in x0..=x1 {
                            let d = pixel_ray(camera, x as f64, y as f64);
                            if ray_hits_sphere(&d, &c, r) {
                                projected += 1;
                                if render.primitive[y as usize * camera.width as usize + x as usize] == apple_prim[i] {
                                    visible += 1;
                                }
                            }
                        }
                    }
                }
            }
            let occlusion = if projected == 0 { 1.0 } else { 1.0 - visible as f64 / projected as f64 };
            AppleTruth {
                id: i as u32,
                centre_base: [a.centre.x, a.centre.y, a.centre.z],
                centre_camera: [c.x, c.y, c.z],
                diameter: 2.0 * r,
                box_camera_min: [c.x - r, c.y - r, c.z - r],
                box_camera_max: [c.x + r, c.y + r, c.z + r],
                projected_pixels: projected,
                visible_pixels: visible,
                occlusion,
                visible: visible > 0,
                lidar_points: lidar_counts[i],
            }
        })
        .collect()
}
