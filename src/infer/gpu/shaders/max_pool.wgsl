// k2 s2 max pool: y[o, c] = max over the (up to 8) inputs table[o, k] of x[., c].

struct Params {
    n_out: u32,
    c: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> table: array<i32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.y * (nwg.x * 64u) + gid.x;
    if (idx >= p.n_out * p.c) {
        return;
    }
    let o = idx / p.c;
    let c = idx % p.c;
    var m = -3.402823e38;
    for (var k = 0u; k < 8u; k = k + 1u) {
        let r = table[o * 8u + k];
        if (r >= 0) {
            m = max(m, x[u32(r) * p.c + c]);
        }
    }
    y[idx] = m;
}
