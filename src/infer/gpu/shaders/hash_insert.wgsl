// Neighbour tables on the GPU, step 1 of 2: a coordinate set's open-addressing hash (linear
// probing, power-of-two capacity). A site's key packs (c - origin) / stride into 11 + 11 + 10
// bits (the host checks the set fits, else it builds the table on the CPU); the value is the
// site's row. Sites are unique, so each insert claims an empty slot with a compare-exchange.

struct Params {
    rows: u32,
    row0: u32,
    mask: u32,
    stride: i32,
    origin: vec3<i32>,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read> coords: array<i32>;
@group(0) @binding(1) var<storage, read_write> keys: array<atomic<u32>>;
@group(0) @binding(2) var<storage, read_write> values: array<u32>;
@group(0) @binding(3) var<uniform> p: Params;

// EMPTY, pack_key and slot_of: hash_common.wgsl.

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let local = gid.y * (nwg.x * 64u) + gid.x;
    if (local >= p.rows) {
        return;
    }
    let i = p.row0 + local;
    let d = (vec3<i32>(coords[3u * local], coords[3u * local + 1u], coords[3u * local + 2u]) - p.origin) / p.stride;
    let key = pack_key(d);
    var s = slot_of(key, p.mask);
    loop {
        let r = atomicCompareExchangeWeak(&keys[s], EMPTY, key);
        if (r.exchanged) {
            values[s] = i;
            return;
        }
        if (r.old_value == key) {
            return;
        }
        // A weak exchange may fail spuriously on an empty slot: try the slot again.
        if (r.old_value != EMPTY) {
            s = (s + 1u) & p.mask;
        }
    }
}
