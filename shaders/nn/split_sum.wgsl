// Sum of the partial results of a split reduction (split-K weight gradients, split bias
// gradients), in split order so the sum is deterministic:
//   out[off + e] (+)= sum_{s < splits} part[s n + e], e < n.
// Shapes: part [splits, n]; out [>= off + n]. Entry point: main. CPU reference: the sums of
// nn::ref_cpu::linear_backward (the order differs, so tests compare with a tolerance).

struct SplitDims {
    n: u32,
    splits: u32,
    off: u32,
    accumulate: u32,
}

@group(0) @binding(0) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<storage, read> part: array<f32>;
@group(0) @binding(2) var<uniform> d: SplitDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = gid.x;
    if e >= d.n {
        return;
    }
    var sum = 0.0;
    for (var s = 0u; s < d.splits; s++) {
        sum += part[s * d.n + e];
    }
    let o = d.off + e;
    if d.accumulate != 0u {
        sum += out[o];
    }
    out[o] = sum;
}
