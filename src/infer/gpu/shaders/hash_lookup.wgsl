// Neighbour tables on the GPU, step 2 of 2: table[o · K + k] = the row of the input site at
// out_coords[o] + offset_k · stride, or -1, looked up in the input set's hash
// (hash_insert.wgsl). Offsets {-1,0,1}³ (K 27), {0,1}³ (K 8, max pool) or {0} (K 1), x-major
// as `kmap::kernel_offsets`.

struct Params {
    rows: u32,
    k: u32,
    mask: u32,
    stride: i32,
    origin: vec3<i32>,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> out_coords: array<i32>;
@group(0) @binding(1) var<storage, read> keys: array<u32>;
@group(0) @binding(2) var<storage, read> values: array<u32>;
@group(0) @binding(3) var<storage, read_write> table: array<i32>;
@group(0) @binding(4) var<uniform> p: Params;

// EMPTY, pack_key and slot_of: hash_common.wgsl.

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.y * (nwg.x * 64u) + gid.x;
    if (idx >= p.rows * p.k) {
        return;
    }
    let o = idx / p.k;
    let kk = idx % p.k;
    var delta = vec3<i32>(0, 0, 0);
    if (p.k == 27u) {
        delta = vec3<i32>(i32(kk / 9u) - 1, i32((kk / 3u) % 3u) - 1, i32(kk % 3u) - 1);
    } else if (p.k == 8u) {
        delta = vec3<i32>(i32(kk / 4u), i32((kk / 2u) % 2u), i32(kk % 2u));
    }
    let c = vec3<i32>(out_coords[3u * o], out_coords[3u * o + 1u], out_coords[3u * o + 2u]) + delta * p.stride;
    let d = (c - p.origin) / p.stride;
    var found = -1;
    // Outside the packed range: no input site can be there.
    if (all(d >= vec3<i32>(0, 0, 0)) && d.x < 2048 && d.y < 2048 && d.z < 1023) {
        let key = pack_key(d);
        var s = slot_of(key, p.mask);
        loop {
            let kv = keys[s];
            if (kv == key) {
                found = i32(values[s]);
                break;
            }
            if (kv == EMPTY) {
                break;
            }
            s = (s + 1u) & p.mask;
        }
    }
    table[idx] = found;
}
