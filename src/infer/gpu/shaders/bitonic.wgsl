// Pruning on the GPU, step 2 of 3: one compare-exchange stage (k, j) of a bitonic sort of
// the (key, site) pairs, best first: the higher key, and on equal keys the lower site — the
// order of the CPU's `kmap::prune_rows`. The stages differ only in (k, j), read through a
// dynamic uniform offset so one bind group serves them all.

struct Params {
    j: u32,
    k: u32,
    n: u32,
    _pad: u32,
}

@group(0) @binding(0) var<storage, read_write> keys: array<vec2<u32>>;
@group(0) @binding(1) var<uniform> p: Params;

fn before(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.x > b.x || (a.x == b.x && a.y < b.y);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.y * (nwg.x * 64u) + gid.x;
    if (i >= p.n) {
        return;
    }
    let l = i ^ p.j;
    if (l <= i) {
        return;
    }
    let a = keys[i];
    let b = keys[l];
    // Blocks with (i & k) == 0 end best first, the others worst first.
    let swap = select(before(a, b), before(b, a), (i & p.k) == 0u);
    if (swap) {
        keys[i] = b;
        keys[l] = a;
    }
}
