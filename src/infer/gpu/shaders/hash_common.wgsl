// Shared by hash_insert.wgsl and hash_lookup.wgsl (prepended to each by the host), so the
// two agree on the key packing and the probe sequence.

const EMPTY: u32 = 0xffffffffu;

// A site's key: (c - origin) / stride packed 11 + 11 + 10 bits (the host checks the set fits).
fn pack_key(d: vec3<i32>) -> u32 {
    return u32(d.x) | (u32(d.y) << 11u) | (u32(d.z) << 22u);
}

fn slot_of(key: u32, mask: u32) -> u32 {
    return ((key * 0x9e3779b1u) >> 7u) & mask;
}
