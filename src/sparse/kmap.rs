//! Kernel maps (see the table in `sparse/mod.rs` for the semantics of each layer).

use super::hash::CoordHash;
use super::Coord;

/// The input-row → output-row pairs of one layer, grouped by kernel offset.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelMap {
    /// Kernel offsets δ in units of the input tensor stride (transposed: of the output's).
    pub offsets: Vec<[i32; 3]>,
    /// For each offset: (input rows, output rows), equal lengths.
    pub pairs: Vec<(Vec<u32>, Vec<u32>)>,
    pub n_in: usize,
    pub n_out: usize,
}

impl KernelMap {
    pub fn volume(&self) -> usize {
        self.offsets.len()
    }

    pub fn pair_count(&self) -> usize {
        self.pairs.iter().map(|(i, _)| i.len()).sum()
    }

    /// Output-stationary form: `table[o * K + k]` = the input row feeding output `o` through
    /// offset `k`, or -1 (what a GPU kernel without float atomics wants).
    pub fn neighbour_table(&self) -> Vec<i32> {
        let k = self.volume();
        let mut t = vec![-1i32; self.n_out * k];
        for (j, (ins, outs)) in self.pairs.iter().enumerate() {
            for (i, o) in ins.iter().zip(outs) {
                t[*o as usize * k + j] = *i as i32;
            }
        }
        t
    }
}

/// Offsets {-1,0,1}³ (k3, centred) or {0,1}³ (k2), in x-major order.
pub fn kernel_offsets(kernel: u32) -> Vec<[i32; 3]> {
    let range: Vec<i32> = match kernel {
        1 => vec![0],
        2 => vec![0, 1],
        3 => vec![-1, 0, 1],
        k => panic!("kernel size {k} is not supported (1, 2 or 3)"),
    };
    let mut v = Vec::new();
    for &x in &range {
        for &y in &range {
            for &z in &range {
                v.push([x, y, z]);
            }
        }
    }
    v
}

fn add(c: Coord, d: [i32; 3], s: i32) -> Coord {
    [c[0] + d[0] * s, c[1] + d[1] * s, c[2] + d[2] * s]
}

/// Pairs out `o` ← in `o + δ·in_stride` for every offset, looking inputs up in `in_hash`.
fn gather_pairs(out_coords: &[Coord], in_hash: &CoordHash, n_in: usize, offsets: Vec<[i32; 3]>, in_stride: i32) -> KernelMap {
    let pairs = offsets
        .iter()
        .map(|d| {
            let (mut ins, mut outs) = (Vec::new(), Vec::new());
            for (o, c) in out_coords.iter().enumerate() {
                if let Some(i) = in_hash.get(add(*c, *d, in_stride)) {
                    ins.push(i);
                    outs.push(o as u32);
                }
            }
            (ins, outs)
        })
        .collect();
    KernelMap { offsets, pairs, n_in, n_out: out_coords.len() }
}

/// `KernelMap::neighbour_table` of `gather_pairs(out_coords, in_hash, …)` built directly and
/// in parallel, without the pair lists (the GPU executor's kernel maps):
/// `table[o · K + k]` = the input row at `out_coords[o] + offsets[k] · in_stride`, or -1.
pub fn neighbour_table(out_coords: &[Coord], in_hash: &CoordHash, offsets: &[[i32; 3]], in_stride: i32) -> Vec<i32> {
    use rayon::prelude::*;
    let k = offsets.len();
    let mut t = vec![-1i32; out_coords.len() * k];
    if k == 0 {
        return t;
    }
    // Chunks of 1024 sites: enough work per task, and the table written in place.
    t.par_chunks_mut(1024 * k).enumerate().for_each(|(chunk, rows)| {
        for (j, row) in rows.chunks_mut(k).enumerate() {
            let c = out_coords[chunk * 1024 + j];
            for (entry, d) in row.iter_mut().zip(offsets) {
                if let Some(i) = in_hash.get(add(c, *d, in_stride)) {
                    *entry = i as i32;
                }
            }
        }
    });
    t
}

/// Submanifold convolution (stride 1): the output keeps the input's coordinates.
pub fn submanifold(coords: &[Coord], hash: &CoordHash, stride: i32, kernel: u32) -> KernelMap {
    gather_pairs(coords, hash, coords.len(), kernel_offsets(kernel), stride)
}

/// `unique(floor(c / 2s) · 2s)`, in order of first appearance, with its hash.
pub fn downsample_coords(coords: &[Coord], stride: i32) -> (Vec<Coord>, CoordHash) {
    let s2 = stride * 2;
    let mut hash = CoordHash::with_capacity(coords.len() / 4 + 8);
    let mut out = Vec::new();
    for c in coords {
        let d = [c[0].div_euclid(s2) * s2, c[1].div_euclid(s2) * s2, c[2].div_euclid(s2) * s2];
        if hash.insert(d, out.len() as u32) as usize == out.len() {
            out.push(d);
        }
    }
    (out, hash)
}

/// Strided convolution (stride 2, kernel 1, 2 or 3) or, with kernel 2, max pooling.
pub fn strided(coords: &[Coord], hash: &CoordHash, stride: i32, kernel: u32) -> (Vec<Coord>, CoordHash, KernelMap) {
    let (out, out_hash) = downsample_coords(coords, stride);
    let map = gather_pairs(&out, hash, coords.len(), kernel_offsets(kernel), stride);
    (out, out_hash, map)
}

/// Generative transposed convolution k2 s2 (GSDN): input at stride `s` (even) makes the 8
/// children `c + δ·s/2`, δ ∈ {0,1}³; output stride `s/2`. Each child has one parent.
pub fn generative_transpose(coords: &[Coord], stride: i32) -> (Vec<Coord>, CoordHash, KernelMap) {
    assert!(stride >= 2 && stride % 2 == 0, "a transposed k2 s2 conv needs an even input stride");
    let half = stride / 2;
    let offsets = kernel_offsets(2);
    let mut hash = CoordHash::with_capacity(coords.len() * 8);
    let mut out = Vec::with_capacity(coords.len() * 8);
    let mut pairs = vec![(Vec::with_capacity(coords.len()), Vec::with_capacity(coords.len())); offsets.len()];
    for (i, c) in coords.iter().enumerate() {
        for (k, d) in offsets.iter().enumerate() {
            let child = add(*c, *d, half);
            let o = hash.insert(child, out.len() as u32);
            if o as usize == out.len() {
                out.push(child);
            }
            pairs[k].0.push(i as u32);
            pairs[k].1.push(o);
        }
    }
    let n_out = out.len();
    (out, hash, KernelMap { offsets, pairs, n_in: coords.len(), n_out })
}

/// Where the rows of two tensors go in their union.
#[derive(Debug, Clone, PartialEq)]
pub struct UnionMap {
    pub coords: Vec<Coord>,
    pub a_rows: Vec<u32>,
    pub b_rows: Vec<u32>,
}

/// The union of two coordinate sets (same stride): `a`'s rows first, then `b`'s new ones.
pub fn union(a: &[Coord], b: &[Coord]) -> (UnionMap, CoordHash) {
    let mut hash = CoordHash::with_capacity(a.len() + b.len());
    let mut coords = Vec::with_capacity(a.len() + b.len());
    let mut rows = |c: &Coord, coords: &mut Vec<Coord>| {
        let r = hash.insert(*c, coords.len() as u32);
        if r as usize == coords.len() {
            coords.push(*c);
        }
        r
    };
    let a_rows = a.iter().map(|c| rows(c, &mut coords)).collect();
    let b_rows = b.iter().map(|c| rows(c, &mut coords)).collect();
    (UnionMap { coords, a_rows, b_rows }, hash)
}

/// Rows to keep when pruning: those with `score > threshold`, at most `max_keep` of them
/// (the highest scores), in their original order.
pub fn prune_rows(scores: &[f32], threshold: f32, max_keep: usize) -> Vec<u32> {
    let mut keep: Vec<u32> = (0..scores.len() as u32).filter(|i| scores[*i as usize] > threshold).collect();
    if keep.len() > max_keep {
        keep.sort_by(|a, b| scores[*b as usize].total_cmp(&scores[*a as usize]).then(a.cmp(b)));
        keep.truncate(max_keep);
        keep.sort_unstable();
    }
    keep
}

/// Reference arithmetic of a convolution over a kernel map (row-major features and
/// weights `[K][c_in][c_out]`): the executors are checked against this, and this against
/// dense convolution.
pub fn conv_reference(map: &KernelMap, features: &[f32], c_in: usize, weights: &[f32], c_out: usize) -> Vec<f32> {
    assert_eq!(features.len(), map.n_in * c_in);
    assert_eq!(weights.len(), map.volume() * c_in * c_out);
    let mut out = vec![0.0f32; map.n_out * c_out];
    for (k, (ins, outs)) in map.pairs.iter().enumerate() {
        let w = &weights[k * c_in * c_out..(k + 1) * c_in * c_out];
        for (i, o) in ins.iter().zip(outs) {
            let x = &features[*i as usize * c_in..(*i as usize + 1) * c_in];
            let y = &mut out[*o as usize * c_out..(*o as usize + 1) * c_out];
            for (ci, xv) in x.iter().enumerate() {
                for (co, yv) in y.iter_mut().enumerate() {
                    *yv += xv * w[ci * c_out + co];
                }
            }
        }
    }
    out
}

/// Reference max pooling over a k2 s2 map; outputs with no input stay 0 (never happens:
/// every pooled output has at least one child).
pub fn max_pool_reference(map: &KernelMap, features: &[f32], c: usize) -> Vec<f32> {
    let mut out = vec![f32::NEG_INFINITY; map.n_out * c];
    for (ins, outs) in &map.pairs {
        for (i, o) in ins.iter().zip(outs) {
            for ch in 0..c {
                let v = features[*i as usize * c + ch];
                let y = &mut out[*o as usize * c + ch];
                if v > *y {
                    *y = v;
                }
            }
        }
    }
    out.iter_mut().filter(|v| v.is_infinite()).for_each(|v| *v = 0.0);
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_direct_neighbour_table_equals_the_pair_lists_table() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for stride in [1, 2, 4] {
            // Unique coordinates (the union of a set with nothing drops duplicates).
            let raw: Vec<super::Coord> = (0..5000).map(|_| std::array::from_fn(|_| rng.random_range(-20..20) * stride)).collect();
            let (u, hash) = super::union(&raw, &[]);
            let coords = u.coords;
            for kernel in [1, 2, 3] {
                let map = super::gather_pairs(&coords, &hash, coords.len(), super::kernel_offsets(kernel), stride);
                assert_eq!(super::neighbour_table(&coords, &hash, &super::kernel_offsets(kernel), stride), map.neighbour_table());
            }
            let (out, _, map) = super::strided(&coords, &hash, stride, 3);
            assert_eq!(super::neighbour_table(&out, &hash, &super::kernel_offsets(3), stride), map.neighbour_table());
        }
    }
}
