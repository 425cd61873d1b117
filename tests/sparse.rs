//! Kernel maps against brute force, and sparse layers against dense 3D convolution.

use std::collections::{HashMap, HashSet};

use ff3d::sparse::hash::CoordHash;
use ff3d::sparse::kmap::{conv_reference, generative_transpose, kernel_offsets, max_pool_reference, prune_rows, strided, submanifold, union, KernelMap};
use ff3d::sparse::{voxelize, Coord};
use rand::{Rng, SeedableRng};

fn rng(seed: u64) -> rand::rngs::StdRng {
    rand::rngs::StdRng::seed_from_u64(seed)
}

/// Random distinct coordinates, multiples of `stride`, within ±`extent` cells.
fn random_coords(r: &mut rand::rngs::StdRng, n: usize, extent: i32, stride: i32) -> Vec<Coord> {
    let mut set = HashSet::new();
    let mut v = Vec::new();
    while v.len() < n {
        let c = [r.random_range(-extent..extent) * stride, r.random_range(-extent..extent) * stride, r.random_range(-extent..extent) * stride];
        if set.insert(c) {
            v.push(c);
        }
    }
    v
}

fn pairs_set(m: &KernelMap) -> HashSet<(usize, u32, u32)> {
    m.pairs.iter().enumerate().flat_map(|(k, (i, o))| i.iter().zip(o).map(move |(a, b)| (k, *a, *b))).collect()
}

#[test]
fn coordinate_hash_matches_a_hashmap() {
    let mut r = rng(1);
    let mut h = CoordHash::with_capacity(4);
    let mut reference = HashMap::new();
    for i in 0..20_000u32 {
        let c = [r.random_range(-300..300), r.random_range(-300..300), r.random_range(-40..40)];
        let got = h.insert(c, i);
        let want = *reference.entry(c).or_insert(i);
        assert_eq!(got, want);
    }
    assert_eq!(h.len(), reference.len());
    for _ in 0..20_000 {
        let c = [r.random_range(-310..310), r.random_range(-310..310), r.random_range(-45..45)];
        assert_eq!(h.get(c), reference.get(&c).copied());
    }
}

#[test]
fn kernel_maps_match_brute_force() {
    let mut r = rng(2);
    for stride in [1, 2, 4] {
        let coords = random_coords(&mut r, 400, 7, stride);
        let hash = CoordHash::from_coords(&coords);
        // Submanifold k3.
        let m = submanifold(&coords, &hash, stride, 3);
        let mut brute = HashSet::new();
        for (k, d) in kernel_offsets(3).iter().enumerate() {
            for (o, co) in coords.iter().enumerate() {
                for (i, ci) in coords.iter().enumerate() {
                    if (0..3).all(|a| ci[a] == co[a] + d[a] * stride) {
                        brute.insert((k, i as u32, o as u32));
                    }
                }
            }
        }
        assert_eq!(pairs_set(&m), brute, "submanifold stride {stride}");
        // Strided k2 and k3: output coordinates and pairs.
        for kernel in [2, 3] {
            let (out, _, m) = strided(&coords, &hash, stride, kernel);
            let want: HashSet<Coord> = coords.iter().map(|c| c.map(|v| v.div_euclid(2 * stride) * 2 * stride)).collect();
            assert_eq!(out.iter().copied().collect::<HashSet<_>>(), want);
            assert_eq!(out.len(), want.len());
            let mut brute = HashSet::new();
            for (k, d) in kernel_offsets(kernel).iter().enumerate() {
                for (o, co) in out.iter().enumerate() {
                    for (i, ci) in coords.iter().enumerate() {
                        if (0..3).all(|a| ci[a] == co[a] + d[a] * stride) {
                            brute.insert((k, i as u32, o as u32));
                        }
                    }
                }
            }
            assert_eq!(pairs_set(&m), brute, "strided k{kernel} stride {stride}");
        }
    }
    // Generative transpose: 8 distinct children per input, each with its one parent.
    let coords = random_coords(&mut r, 300, 6, 4);
    let (out, _, m) = generative_transpose(&coords, 4);
    assert_eq!(out.len(), coords.len() * 8);
    for (k, (ins, outs)) in m.pairs.iter().enumerate() {
        let d = kernel_offsets(2)[k];
        for (i, o) in ins.iter().zip(outs) {
            let (c, child) = (coords[*i as usize], out[*o as usize]);
            assert_eq!(child, [c[0] + 2 * d[0], c[1] + 2 * d[1], c[2] + 2 * d[2]]);
        }
    }
    // Union.
    let a = random_coords(&mut r, 200, 5, 2);
    let b = random_coords(&mut r, 200, 5, 2);
    let (u, _) = union(&a, &b);
    let want: HashSet<Coord> = a.iter().chain(&b).copied().collect();
    assert_eq!(u.coords.len(), want.len());
    assert_eq!(&u.coords[..a.len()], &a[..]);
    for (i, c) in a.iter().enumerate() {
        assert_eq!(u.coords[u.a_rows[i] as usize], *c);
    }
    for (i, c) in b.iter().enumerate() {
        assert_eq!(u.coords[u.b_rows[i] as usize], *c);
    }
    // The neighbour table holds the same pairs.
    let coords = random_coords(&mut r, 100, 4, 1);
    let m = submanifold(&coords, &CoordHash::from_coords(&coords), 1, 3);
    let t = m.neighbour_table();
    for (k, (ins, outs)) in m.pairs.iter().enumerate() {
        for (i, o) in ins.iter().zip(outs) {
            assert_eq!(t[*o as usize * 27 + k], *i as i32);
        }
    }
    assert_eq!(t.iter().filter(|v| **v >= 0).count(), m.pair_count());
}

/// A dense grid over the cube [lo, lo + n) in finest cells.
struct Dense {
    lo: i32,
    n: i32,
    c: usize,
    data: Vec<f32>,
}

impl Dense {
    fn new(lo: i32, n: i32, c: usize) -> Self {
        Dense { lo, n, c, data: vec![0.0; (n * n * n) as usize * c] }
    }
    fn idx(&self, p: Coord) -> Option<usize> {
        let q = [p[0] - self.lo, p[1] - self.lo, p[2] - self.lo];
        q.iter().all(|v| *v >= 0 && *v < self.n).then(|| ((q[0] * self.n + q[1]) * self.n + q[2]) as usize * self.c)
    }
    fn get(&self, p: Coord, ch: usize) -> f32 {
        self.idx(p).map_or(0.0, |i| self.data[i + ch])
    }
}

fn scatter(coords: &[Coord], feats: &[f32], c: usize) -> Dense {
    let mut d = Dense::new(-40, 80, c);
    for (r, p) in coords.iter().enumerate() {
        let i = d.idx(*p).unwrap();
        d.data[i..i + c].copy_from_slice(&feats[r * c..(r + 1) * c]);
    }
    d
}

/// Dense convolution evaluated at `at`: Σ_δ W_δ · x(at + δ·step).
fn dense_conv_at(x: &Dense, at: Coord, offsets: &[[i32; 3]], step: i32, w: &[f32], cin: usize, cout: usize) -> Vec<f32> {
    let mut y = vec![0.0; cout];
    for (k, d) in offsets.iter().enumerate() {
        let p = [at[0] + d[0] * step, at[1] + d[1] * step, at[2] + d[2] * step];
        for ci in 0..cin {
            let v = x.get(p, ci);
            for (co, yv) in y.iter_mut().enumerate() {
                *yv += v * w[(k * cin + ci) * cout + co];
            }
        }
    }
    y
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn sparse_layers_equal_dense_convolution() {
    let mut r = rng(3);
    let (cin, cout) = (4, 5);
    let rand_vec = |r: &mut rand::rngs::StdRng, n: usize| (0..n).map(|_| r.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
    for stride in [1, 2] {
        let coords = random_coords(&mut r, 250, 6, stride);
        let hash = CoordHash::from_coords(&coords);
        let feats = rand_vec(&mut r, coords.len() * cin);
        let dense = scatter(&coords, &feats, cin);
        // Submanifold k3: dense conv at the input sites.
        let w = rand_vec(&mut r, 27 * cin * cout);
        let m = submanifold(&coords, &hash, stride, 3);
        let y = conv_reference(&m, &feats, cin, &w, cout);
        let want: Vec<f32> = coords.iter().flat_map(|c| dense_conv_at(&dense, *c, &kernel_offsets(3), stride, &w, cin, cout)).collect();
        assert!(max_diff(&y, &want) <= 1e-5, "submanifold {}", max_diff(&y, &want));
        // Strided k3 and k2: dense conv with stride 2s at the output sites.
        for kernel in [2u32, 3] {
            let kv = kernel_offsets(kernel);
            let w = rand_vec(&mut r, kv.len() * cin * cout);
            let (out, _, m) = strided(&coords, &hash, stride, kernel);
            let y = conv_reference(&m, &feats, cin, &w, cout);
            let want: Vec<f32> = out.iter().flat_map(|c| dense_conv_at(&dense, *c, &kv, stride, &w, cin, cout)).collect();
            assert!(max_diff(&y, &want) <= 1e-5, "strided k{kernel}");
            // Every other site of the strided dense output lattice is zero for a conv with
            // no input in its window, so the sparse output set loses nothing.
        }
        // 1x1 conv is per-row matmul.
        let w = rand_vec(&mut r, cin * cout);
        let m = submanifold(&coords, &hash, stride, 1);
        let y = conv_reference(&m, &feats, cin, &w, cout);
        let want: Vec<f32> = (0..coords.len()).flat_map(|i| (0..cout).map(|co| (0..cin).map(|ci| feats[i * cin + ci] * w[ci * cout + co]).sum::<f32>()).collect::<Vec<_>>()).collect();
        assert!(max_diff(&y, &want) <= 1e-5);
    }
    // Generative transpose k2 s2 from stride 4: dense transposed conv at every child.
    let coords = random_coords(&mut r, 150, 5, 4);
    let feats = rand_vec(&mut r, coords.len() * cin);
    let dense = scatter(&coords, &feats, cin);
    let w = rand_vec(&mut r, 8 * cin * cout);
    let (out, _, m) = generative_transpose(&coords, 4);
    let y = conv_reference(&m, &feats, cin, &w, cout);
    let kv = kernel_offsets(2);
    let want: Vec<f32> = out
        .iter()
        .flat_map(|p| {
            // out(p) = Σ_δ W_δ x(p − δ·2) over parents at stride-4 sites.
            let mut acc = vec![0.0; cout];
            for (k, d) in kv.iter().enumerate() {
                let parent = [p[0] - 2 * d[0], p[1] - 2 * d[1], p[2] - 2 * d[2]];
                if parent.iter().all(|v| v.rem_euclid(4) == 0) {
                    for ci in 0..cin {
                        for co in 0..cout {
                            acc[co] += dense.get(parent, ci) * w[(k * cin + ci) * cout + co];
                        }
                    }
                }
            }
            acc
        })
        .collect();
    assert!(max_diff(&y, &want) <= 1e-5, "transpose {}", max_diff(&y, &want));
    // Max pool k2 s2 against the dense max over each 2x2x2 block of active sites.
    let coords = random_coords(&mut r, 300, 6, 1);
    let hash = CoordHash::from_coords(&coords);
    let feats = rand_vec(&mut r, coords.len() * 3);
    let (out, _, m) = strided(&coords, &hash, 1, 2);
    let y = max_pool_reference(&m, &feats, 3);
    let active: HashMap<Coord, usize> = coords.iter().enumerate().map(|(i, c)| (*c, i)).collect();
    for (o, c) in out.iter().enumerate() {
        for ch in 0..3 {
            let mut best = f32::NEG_INFINITY;
            for d in kernel_offsets(2) {
                if let Some(i) = active.get(&[c[0] + d[0], c[1] + d[1], c[2] + d[2]]) {
                    best = best.max(feats[i * 3 + ch]);
                }
            }
            assert_eq!(y[o * 3 + ch], best);
        }
    }
}

#[test]
fn union_add_with_missing_rows_as_zero() {
    let a: Vec<Coord> = vec![[0, 0, 0], [2, 0, 0]];
    let b: Vec<Coord> = vec![[2, 0, 0], [0, 2, 0]];
    let (u, _) = union(&a, &b);
    assert_eq!(u.coords, vec![[0, 0, 0], [2, 0, 0], [0, 2, 0]]);
    assert_eq!((u.a_rows.clone(), u.b_rows.clone()), (vec![0, 1], vec![1, 2]));
    let (fa, fb) = ([1.0f32, 2.0], [10.0f32, 20.0]);
    let mut sum = vec![0.0; u.coords.len()];
    u.a_rows.iter().zip(fa).for_each(|(r, v)| sum[*r as usize] += v);
    u.b_rows.iter().zip(fb).for_each(|(r, v)| sum[*r as usize] += v);
    assert_eq!(sum, vec![1.0, 12.0, 20.0]);
}

#[test]
fn pruning_keeps_top_scores_above_threshold_in_order() {
    let scores = [0.1, 0.9, 0.5, 0.95, 0.2, 0.5];
    assert_eq!(prune_rows(&scores, 0.3, 10), vec![1, 2, 3, 5]);
    assert_eq!(prune_rows(&scores, 0.3, 2), vec![1, 3]);
    assert_eq!(prune_rows(&scores, 0.99, 10), Vec::<u32>::new());
}

#[test]
fn voxelization_means_colours_per_cell() {
    let xyz = [[0.001f32, 0.002, 0.003], [0.009, 0.001, 0.0], [0.011, 0.0, 0.0], [-0.001, 0.0, 0.0], [f32::NAN, 0.0, 0.0]];
    let rgb = [[1.0f32, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.5], [1.0, 1.0, 1.0]];
    let v = voxelize(&xyz, &rgb, 0.01);
    assert_eq!(v.coords, vec![[0, 0, 0], [1, 0, 0], [-1, 0, 0]]);
    assert_eq!(v.counts, vec![2, 1, 1]);
    assert_eq!(v.features[0], [0.5, 0.5, 0.0]);
    assert_eq!(v.dropped, 1);
}

#[test]
fn cpu_executor_layers_equal_the_reference_arithmetic() {
    use candle_core::{Device, Tensor};
    use ff3d::infer::cpu::{conv, max_pool, union_add, Sparse};
    use ff3d::model::Kernel;
    let mut r = rng(8);
    let (cin, cout) = (5, 7);
    let rand_vec = |r: &mut rand::rngs::StdRng, n: usize| (0..n).map(|_| r.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
    let rows = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    for (kernel, stride) in [(Kernel::Sub3, 2), (Kernel::Down3, 2), (Kernel::Down1, 2), (Kernel::One, 1), (Kernel::Up2, 4)] {
        let coords = random_coords(&mut r, 300, 6, stride);
        let feats = rand_vec(&mut r, coords.len() * cin);
        let w = rand_vec(&mut r, kernel.volume() * cin * cout);
        let x = Sparse::new(coords.clone(), stride, &feats, cin).unwrap();
        let wt = Tensor::from_slice(&w, (kernel.volume(), cin, cout), &Device::Cpu).unwrap();
        let y = conv(&x, &wt, kernel, cin, cout).unwrap();
        let hash = CoordHash::from_coords(&coords);
        let (want_coords, map) = match kernel {
            Kernel::Sub3 => (coords.clone(), submanifold(&coords, &hash, stride, 3)),
            Kernel::One => (coords.clone(), submanifold(&coords, &hash, stride, 1)),
            Kernel::Down3 | Kernel::Down1 => {
                let (c, _, m) = strided(&coords, &hash, stride, if kernel == Kernel::Down3 { 3 } else { 1 });
                (c, m)
            }
            Kernel::Up2 => {
                let (c, _, m) = generative_transpose(&coords, stride);
                (c, m)
            }
        };
        assert_eq!(*y.coords, want_coords, "{kernel:?} coordinates");
        let want = conv_reference(&map, &feats, cin, &w, cout);
        assert!(max_diff(&rows(&y.feats), &want) <= 1e-5, "{kernel:?}: {}", max_diff(&rows(&y.feats), &want));
    }
    let coords = random_coords(&mut r, 300, 6, 1);
    let feats = rand_vec(&mut r, coords.len() * 3);
    let x = Sparse::new(coords.clone(), 1, &feats, 3).unwrap();
    let y = max_pool(&x).unwrap();
    let (_, _, m) = strided(&coords, &CoordHash::from_coords(&coords), 1, 2);
    assert_eq!(rows(&y.feats), max_pool_reference(&m, &feats, 3));
    let (a, b) = (random_coords(&mut r, 100, 4, 2), random_coords(&mut r, 100, 4, 2));
    let (fa, fb) = (rand_vec(&mut r, 100 * 3), rand_vec(&mut r, 100 * 3));
    let s = union_add(&Sparse::new(a.clone(), 2, &fa, 3).unwrap(), &Sparse::new(b.clone(), 2, &fb, 3).unwrap()).unwrap();
    let (u, _) = union(&a, &b);
    let mut want = vec![0.0f32; u.coords.len() * 3];
    for (i, r) in u.a_rows.iter().enumerate() {
        (0..3).for_each(|c| want[*r as usize * 3 + c] += fa[i * 3 + c]);
    }
    for (i, r) in u.b_rows.iter().enumerate() {
        (0..3).for_each(|c| want[*r as usize * 3 + c] += fb[i * 3 + c]);
    }
    assert!(max_diff(&rows(&s.feats), &want) <= 1e-6);
}
