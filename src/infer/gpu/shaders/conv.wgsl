// Sparse convolution, output-stationary: each invocation computes one output feature
// y[o, co] = act(Σ_k Σ_ci x[table[o, k], ci] · W[k, ci, co] + bias[co]).
// table[o, k] = -1 where the neighbour is missing. Batch norm is folded into W and bias on
// the host; the activation is fused (0 none, 1 ReLU, 2 ELU), and so is a union-add that
// follows it: with `scatter`, output row o goes to row out_rows[o] of y, onto what is there
// (the other operand, gathered into y beforehand). WGSL has no float atomics,
// hence gather per output instead of scatter per input.

struct Params {
    n_out: u32,
    k: u32,
    c_in: u32,
    c_out: u32,
    act: u32,
    has_bias: u32,
    // 1: add residual[o, co] before the activation (a residual block's add, fused).
    has_residual: u32,
    // 1: y[out_rows[o], co] += result (a union-add after the activation, fused).
    scatter: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> table: array<i32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;
@group(0) @binding(6) var<storage, read> residual: array<f32>;
@group(0) @binding(7) var<storage, read> out_rows: array<i32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    // Two-dimensional dispatch: more than 65 535 workgroups do not fit one dimension.
    let idx = gid.y * (nwg.x * 64u) + gid.x;
    if (idx >= p.n_out * p.c_out) {
        return;
    }
    let o = idx / p.c_out;
    let co = idx % p.c_out;
    var acc = 0.0;
    for (var kk = 0u; kk < p.k; kk = kk + 1u) {
        let r = table[o * p.k + kk];
        if (r < 0) {
            continue;
        }
        let xb = u32(r) * p.c_in;
        let wb = kk * p.c_in * p.c_out + co;
        for (var ci = 0u; ci < p.c_in; ci = ci + 1u) {
            acc = acc + x[xb + ci] * w[wb + ci * p.c_out];
        }
    }
    if (p.has_bias == 1u) {
        acc = acc + bias[co];
    }
    if (p.has_residual == 1u) {
        acc = acc + residual[idx];
    }
    if (p.act == 1u) {
        acc = max(acc, 0.0);
    } else if (p.act == 2u) {
        if (acc < 0.0) {
            acc = exp(acc) - 1.0;
        }
    }
    if (p.scatter == 1u) {
        let dst = u32(out_rows[o]) * p.c_out + co;
        y[dst] = y[dst] + acc;
    } else {
        y[idx] = acc;
    }
}
