//! Sparse voxel tensors' structure, kept apart from the arithmetic: voxelization, the
//! coordinate hash, and kernel maps with MinkowskiEngine's semantics. Executors (CPU, GPU)
//! take these maps and do the multiply-adds.
//!
//! Coordinates are integer voxel indices at the finest resolution; a tensor at *tensor
//! stride* `s` has coordinates that are multiples of `s`.
//!
//! | layer | output coordinates | pairs (input row → output row) per kernel offset δ |
//! | --- | --- | --- |
//! | submanifold conv k3, stride 1 | the input's | out `o` ← in `o + δ·s`, δ ∈ {-1,0,1}³ |
//! | strided conv k (2 or 3), stride 2 | `unique(floor(c / 2s) · 2s)` | out `o` ← in `o + δ·s`; δ ∈ {-1,0,1}³ for k3 (centred), {0,1}³ for k2 (ME's `[0, K)` for even K) |
//! | generative transposed conv k2, stride 2 | every child `c + δ·s/2`, δ ∈ {0,1}³, of every input `c` (GSDN: creates voxels) | out `c + δ·s/2` ← in `c` |
//! | max pool k2 s2 | as the strided conv | out `o` ← in `o + δ·s`, δ ∈ {0,1}³; the max over pairs |
//! | union add | `a ∪ b` (a's rows first, then b's new ones) | rows of `a` and of `b` → their rows in the union; a missing side adds 0 |
//! | pruning | the kept rows, in order | kept row → new row |

pub mod hash;
pub mod kmap;
pub mod voxel;

pub use hash::CoordHash;
pub use kmap::{KernelMap, UnionMap};
pub use voxel::{voxelize, Voxels, MAX_VOXEL_INDEX};

/// An integer voxel coordinate.
pub type Coord = [i32; 3];
