//! The occlusion label for real labelled scans, as the paper computes it (section 4.2.3):
//! voxelize the region of interest, take the voxels nearer the camera than the fruit
//! (the foreground), project them into the image, and compare with the fruit's projected
//! area: O = |fruit ∩ foreground| / |fruit|.

use std::collections::HashSet;

use crate::sensor::camera::CameraModel;

/// Estimates the occlusion ratio of the fruit (centre `c`, radius `r`, camera frame) from
/// the scan's points (camera frame). Points within `r + margin` of the centre are the
/// fruit's own (the margin absorbs range noise); each foreground voxel covers a square of
/// its edge at its depth.
pub fn estimate_occlusion(points: &[[f32; 3]], c: [f64; 3], r: f64, camera: &CameraModel, voxel: f64, margin: f64) -> Option<f64> {
    if c[2] <= r {
        return None;
    }
    // The fruit's silhouette: pixels whose centre ray meets the sphere.
    let (u0, v0) = camera.project(c, 0.0)?;
    let rad = (camera.fx.max(camera.fy) * r / (c[2] - r)).ceil() + 2.0;
    let (x0, x1) = ((u0 - rad).floor().max(0.0) as i64, (u0 + rad).ceil().min(camera.width as f64 - 1.0) as i64);
    let (y0, y1) = ((v0 - rad).floor().max(0.0) as i64, (v0 + rad).ceil().min(camera.height as f64 - 1.0) as i64);
    let mut silhouette = HashSet::new();
    let cn2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
    for y in y0..=y1 {
        for x in x0..=x1 {
            let d = camera.ray_through_pixel(x as f64, y as f64);
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let b = (d[0] * c[0] + d[1] * c[1] + d[2] * c[2]) / n;
            if b > 0.0 && cn2 - b * b <= r * r {
                silhouette.insert((x, y));
            }
        }
    }
    if silhouette.is_empty() {
        return None;
    }
    // Foreground voxels in the fruit's viewing cone, nearer than its centre.
    let mut voxels = HashSet::new();
    for p in points {
        let p = [p[0] as f64, p[1] as f64, p[2] as f64];
        if p[2] >= c[2] || p[2] <= 0.0 {
            continue;
        }
        let d2 = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
        if d2 <= (r + margin).powi(2) {
            continue;
        }
        let Some((u, v)) = camera.project(p, 0.0) else { continue };
        if u < x0 as f64 - rad || u > x1 as f64 + rad || v < y0 as f64 - rad || v > y1 as f64 + rad {
            continue;
        }
        voxels.insert([(p[0] / voxel).floor() as i64, (p[1] / voxel).floor() as i64, (p[2] / voxel).floor() as i64]);
    }
    let mut covered = HashSet::new();
    for v in voxels {
        let centre = [(v[0] as f64 + 0.5) * voxel, (v[1] as f64 + 0.5) * voxel, (v[2] as f64 + 0.5) * voxel];
        let Some((u, w)) = camera.project(centre, 0.0) else { continue };
        let half = 0.5 * camera.fx * voxel / centre[2];
        for y in (w - half).floor() as i64..=(w + half).ceil() as i64 {
            for x in (u - half).floor() as i64..=(u + half).ceil() as i64 {
                if silhouette.contains(&(x, y)) {
                    covered.insert((x, y));
                }
            }
        }
    }
    Some(covered.len() as f64 / silhouette.len() as f64)
}
