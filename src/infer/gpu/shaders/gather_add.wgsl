// Row gather with an optional second source: y[i, c] = a[ia[i], c] + b[ib[i], c], a missing
// row (index -1) counting as 0. Serves union-add (both sources), pruning (one source) and
// the residual add on equal coordinates (identity indices), with an optional fused ReLU.

struct Params {
    n: u32,
    c: u32,
    relu: u32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> ia: array<i32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> ib: array<i32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.y * (nwg.x * 64u) + gid.x;
    if (idx >= p.n * p.c) {
        return;
    }
    let i = idx / p.c;
    let c = idx % p.c;
    var v = 0.0;
    let ra = ia[i];
    if (ra >= 0) {
        v = v + a[u32(ra) * p.c + c];
    }
    let rb = ib[i];
    if (rb >= 0) {
        v = v + b[u32(rb) * p.c + c];
    }
    if (p.relu == 1u) {
        v = max(v, 0.0);
    }
    y[idx] = v;
}
