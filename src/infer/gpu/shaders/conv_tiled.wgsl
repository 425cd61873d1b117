// Sparse convolution, output-stationary, tiled: a 16×16 workgroup computes a tile of 16
// output sites × 16 output channels, y[o, co] = act(Σ_k Σ_ci x[table[o, k], ci] · W[k, ci, co]
// + bias[co]). For each kernel offset the workgroup gathers a 16-site × 16-channel tile of
// input features (through the neighbour table, -1 = missing → 0) and a 16×16 tile of weights
// into workgroup memory, then every invocation accumulates its output from the two tiles.
// Batch norm is folded into W and bias on the host; the activation is fused (0 none, 1 ReLU,
// 2 ELU), and so is a residual block's add, and a union-add after the activation (with
// `scatter`, output row o goes onto row out_rows[o] of y, prefilled with the other operand).
// WGSL has no float atomics, hence gather per output instead of scatter per input.

struct Params {
    n_out: u32,
    k: u32,
    c_in: u32,
    c_out: u32,
    act: u32,
    has_bias: u32,
    // Row tiles per unit of the z dispatch dimension (tiles past 65 535 fold into z).
    tiles_per_z: u32,
    // 1: add residual[o, co] before the activation (a residual block's add, fused).
    has_residual: u32,
    // 1: y[out_rows[o], co] += result (a union-add after the activation, fused).
    scatter: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> table: array<i32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;
@group(0) @binding(6) var<storage, read> residual: array<f32>;
@group(0) @binding(7) var<storage, read> out_rows: array<i32>;

const T: u32 = 16u;
var<workgroup> xs: array<array<f32, 16>, 16>;   // [site][ci]
var<workgroup> ws: array<array<f32, 16>, 16>;   // [ci][co]
var<workgroup> rows: array<i32, 16>;

@compute @workgroup_size(16, 16)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x; // output channel within the tile
    let ty = lid.y; // output site within the tile
    let co = wid.x * T + tx;
    let row_tile = wid.y + wid.z * p.tiles_per_z;
    let o = row_tile * T + ty;
    var acc = 0.0;
    for (var kk = 0u; kk < p.k; kk = kk + 1u) {
        // The table entry of each site of the tile, once per offset.
        if (tx == 0u) {
            var r = -1;
            if (o < p.n_out) {
                r = table[o * p.k + kk];
            }
            rows[ty] = r;
        }
        workgroupBarrier();
        for (var c0 = 0u; c0 < p.c_in; c0 = c0 + T) {
            // Feature tile: site ty, channel c0 + tx.
            let r = rows[ty];
            var xv = 0.0;
            if (r >= 0 && c0 + tx < p.c_in) {
                xv = x[u32(r) * p.c_in + c0 + tx];
            }
            xs[ty][tx] = xv;
            // Weight tile: input channel c0 + ty, output channel co.
            var wv = 0.0;
            if (c0 + ty < p.c_in && co < p.c_out) {
                wv = w[(kk * p.c_in + c0 + ty) * p.c_out + co];
            }
            ws[ty][tx] = wv;
            workgroupBarrier();
            for (var j = 0u; j < T; j = j + 1u) {
                acc = acc + xs[ty][j] * ws[j][tx];
            }
            workgroupBarrier();
        }
    }
    if (o >= p.n_out || co >= p.c_out) {
        return;
    }
    if (p.has_bias == 1u) {
        acc = acc + bias[co];
    }
    if (p.has_residual == 1u) {
        acc = acc + residual[o * p.c_out + co];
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
        y[o * p.c_out + co] = acc;
    }
}
