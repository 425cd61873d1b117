// Head decode, first half, on the GPU: a site survives when any class scores above the
// threshold (score = sigmoid(cls) · sigmoid(centerness), as the CPU decode). Survivors are
// appended through an atomic counter with their raw head values, so only they are read
// back; the host sorts them (the append order is not deterministic) and finishes the decode
// (boxes from exp of the distances, per-level top-k, 3D NMS).

struct Params {
    n: u32,
    classes: u32,
    threshold: f32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> cls: array<f32>;
@group(0) @binding(1) var<storage, read> ctr: array<f32>;
@group(0) @binding(2) var<storage, read> reg: array<f32>;
@group(0) @binding(3) var<storage, read> occ: array<f32>;
@group(0) @binding(4) var<storage, read_write> count: atomic<u32>;
// Per survivor: [site index (as bits), cls × classes, ctr, reg × 6, occ].
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

fn sigmoid(v: f32) -> f32 {
    return 1.0 / (1.0 + exp(-v));
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * (nwg.x * 64u) + gid.x;
    if (i >= p.n) {
        return;
    }
    let c = sigmoid(ctr[i]);
    var keep = false;
    for (var k = 0u; k < p.classes; k = k + 1u) {
        if (sigmoid(cls[i * p.classes + k]) * c > p.threshold) {
            keep = true;
        }
    }
    if (!keep) {
        return;
    }
    let slot = atomicAdd(&count, 1u);
    let stride = p.classes + 9u;
    let base = slot * stride;
    out[base] = bitcast<f32>(i);
    for (var k = 0u; k < p.classes; k = k + 1u) {
        out[base + 1u + k] = cls[i * p.classes + k];
    }
    out[base + 1u + p.classes] = ctr[i];
    for (var d = 0u; d < 6u; d = d + 1u) {
        out[base + 2u + p.classes + d] = reg[i * 6u + d];
    }
    out[base + 8u + p.classes] = occ[i];
}
