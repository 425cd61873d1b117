//! Voxelization of coloured points: one voxel per occupied cell of `voxel_size`, features
//! the mean colour of its points (normalised to 0..1).

use super::hash::{CoordHash, COORD_LIMIT};
use super::Coord;

#[derive(Debug, Clone, PartialEq)]
pub struct Voxels {
    pub voxel_size: f32,
    /// Voxel indices: `floor(p / voxel_size)`.
    pub coords: Vec<Coord>,
    /// Mean r, g, b of the voxel's points, 0..1, row-major `[n][3]`.
    pub features: Vec<[f32; 3]>,
    /// Points per voxel.
    pub counts: Vec<u32>,
    /// Points dropped for being non-finite or beyond the coordinate range.
    pub dropped: usize,
}

/// The largest voxel index (in magnitude) [`voxelize`] keeps: half the coordinate hash's
/// range, so that strided coordinates and kernel offsets stay inside it.
pub const MAX_VOXEL_INDEX: f32 = (COORD_LIMIT / 2) as f32;

/// Voxelizes points with colours (0..1). Voxels keep the order of their first point.
pub fn voxelize(xyz: &[[f32; 3]], rgb: &[[f32; 3]], voxel_size: f32) -> Voxels {
    assert!(voxel_size > 0.0, "voxel size must be positive");
    let mut hash = CoordHash::with_capacity(xyz.len() / 2);
    let mut coords = Vec::new();
    let mut sums: Vec<[f32; 3]> = Vec::new();
    let mut counts: Vec<u32> = Vec::new();
    let mut dropped = 0;
    let inv = 1.0 / voxel_size;
    for (p, c) in xyz.iter().zip(rgb) {
        let v = [(p[0] * inv).floor(), (p[1] * inv).floor(), (p[2] * inv).floor()];
        if !v.iter().all(|x| x.is_finite() && x.abs() < MAX_VOXEL_INDEX) {
            dropped += 1;
            continue;
        }
        let coord = [v[0] as i32, v[1] as i32, v[2] as i32];
        let i = hash.insert(coord, coords.len() as u32) as usize;
        if i == coords.len() {
            coords.push(coord);
            sums.push([0.0; 3]);
            counts.push(0);
        }
        for k in 0..3 {
            sums[i][k] += c[k];
        }
        counts[i] += 1;
    }
    let features = sums.iter().zip(&counts).map(|(s, n)| [s[0] / *n as f32, s[1] / *n as f32, s[2] / *n as f32]).collect();
    Voxels { voxel_size, coords, features, counts, dropped }
}
