// The second pass of a split pooling (pool.wgsl with several splits): combines the splits'
// partials in split order, so the result is deterministic.
//   mean: y = sum_j py[j] / max(sum_j count[j], 1), ty likewise, arg = the set's count;
//   max:  the first split whose best is largest (strictly larger than every earlier split's),
//         so n* is the first masked element of largest value, as in one pass.
// Shapes: py, pty, parg [splits, sets cols] (parg u32: counts or n*); y, ty, arg [sets, cols].
// Entry points: combine_mean, combine_max. CPU reference: nn::ref_cpu::pool_forward.

struct PoolDims {
    sets: u32,
    n: u32,
    cols: u32,
    tangent: u32,
    split: u32,
    splits: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read_write> ty: array<f32>;
@group(0) @binding(2) var<storage, read_write> arg: array<u32>;
@group(0) @binding(3) var<storage, read> py: array<f32>;
@group(0) @binding(4) var<storage, read> pty: array<f32>;
@group(0) @binding(5) var<storage, read> parg: array<u32>;
@group(0) @binding(6) var<uniform> d: PoolDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn combine_mean(@builtin(global_invocation_id) gid: vec3<u32>) {
    let sc = d.sets * d.cols;
    let i = gid.x;
    if i >= sc {
        return;
    }
    var acc = 0.0;
    var tacc = 0.0;
    var count = 0u;
    for (var j = 0u; j < d.splits; j++) {
        acc += py[j * sc + i];
        if d.tangent != 0u {
            tacc += pty[j * sc + i];
        }
        count += parg[j * sc + i];
    }
    let k = max(f32(count), 1.0);
    y[i] = acc / k;
    if d.tangent != 0u {
        ty[i] = tacc / k;
    }
    arg[i] = count;
}

@compute @workgroup_size(WG)
fn combine_max(@builtin(global_invocation_id) gid: vec3<u32>) {
    let sc = d.sets * d.cols;
    let i = gid.x;
    if i >= sc {
        return;
    }
    var acc = 0.0;
    var tacc = 0.0;
    var best = d.n;
    for (var j = 0u; j < d.splits; j++) {
        let a = parg[j * sc + i];
        if a < d.n && (best == d.n || py[j * sc + i] > acc) {
            best = a;
            acc = py[j * sc + i];
            tacc = pty[j * sc + i];
        }
    }
    y[i] = acc;
    if d.tangent != 0u {
        ty[i] = tacc;
    }
    arg[i] = best;
}
