// Pruning on the GPU, step 3 of 3: each of the first `keep` sorted pairs whose key is above
// -inf's (the site has a parent) sets its site's bit in the keep mask. The mask (one bit a
// site) is all the host reads back: it needs the kept coordinates for the next kernel maps.

struct Params {
    rows: u32,
    row0: u32,
    floor: u32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> keys: array<vec2<u32>>;
@group(0) @binding(1) var<storage, read_write> mask: array<atomic<u32>>;
@group(0) @binding(2) var<uniform> p: Params;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let local = gid.y * (nwg.x * 64u) + gid.x;
    if (local >= p.rows) {
        return;
    }
    let kv = keys[p.row0 + local];
    if (kv.x > p.floor) {
        atomicOr(&mask[kv.y >> 5u], 1u << (kv.y & 31u));
    }
}
