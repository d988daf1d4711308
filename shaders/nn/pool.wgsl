// Masked mean or max pooling over sets (DeepSets / PointNet), with tangent.
//   mean: y[s, c] = sum_n m[s, n] x[s n, c] / max(sum_n m, 1);
//   max:  y[s, c] = x[s n*, c] at the first masked n* of largest value (0 for an empty set);
//   ty uses the same weights (mean) or the same n* (max); arg[s, c] = the set's count (mean,
//   for the backward) or n* (max; N if empty).
// Shapes: x, tx [sets N, cols]; mask [sets, N] (1 keep, 0 drop); y, ty [sets, cols]; arg (u32)
// [sets, cols]. Entry points: pool_mean, pool_max (one pipeline per mode: a CPU adapter runs
// both sides of a branch on a uniform). Invocation x is one (set, column); workgroup y walks the
// elements [y split, (y + 1) split) of its set. With one split it writes y, ty and arg; with
// several (too few sets x columns for the device) it writes its partial (sums and count, or best
// value, its tangent and n*) at [y, sets cols] of y, ty and arg, and pool_combine.wgsl combines
// them in split order. Backward in pool_backward.wgsl. CPU reference: nn::ref_cpu::pool_forward.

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
@group(0) @binding(3) var<storage, read> x: array<f32>;
@group(0) @binding(4) var<storage, read> tx: array<f32>;
@group(0) @binding(5) var<storage, read> mask: array<f32>;
@group(0) @binding(6) var<uniform> d: PoolDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn pool_mean(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = gid.x;
    if i >= d.sets * d.cols {
        return;
    }
    let s = i / d.cols;
    let c = i % d.cols;
    let n0 = wid.y * d.split;
    let n1 = min(n0 + d.split, d.n);
    var acc = 0.0;
    var tacc = 0.0;
    var count = 0u;
    for (var n = n0; n < n1; n++) {
        if mask[s * d.n + n] != 0.0 {
            let o = (s * d.n + n) * d.cols + c;
            acc += x[o];
            if d.tangent != 0u {
                tacc += tx[o];
            }
            count += 1u;
        }
    }
    var o = i;
    if d.splits > 1u {
        o = wid.y * d.sets * d.cols + i;
    } else {
        let k = max(f32(count), 1.0);
        acc /= k;
        tacc /= k;
    }
    y[o] = acc;
    if d.tangent != 0u {
        ty[o] = tacc;
    }
    arg[o] = count;
}

@compute @workgroup_size(WG)
fn pool_max(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = gid.x;
    if i >= d.sets * d.cols {
        return;
    }
    let s = i / d.cols;
    let c = i % d.cols;
    let n0 = wid.y * d.split;
    let n1 = min(n0 + d.split, d.n);
    var acc = 0.0;
    var best = d.n;
    for (var n = n0; n < n1; n++) {
        let o = (s * d.n + n) * d.cols + c;
        if mask[s * d.n + n] != 0.0 && (best == d.n || x[o] > acc) {
            best = n;
            acc = x[o];
        }
    }
    var tacc = 0.0;
    if best < d.n && d.tangent != 0u {
        tacc = tx[(s * d.n + best) * d.cols + c];
    }
    var o = i;
    if d.splits > 1u {
        o = wid.y * d.sets * d.cols + i;
    }
    y[o] = acc;
    if d.tangent != 0u {
        ty[o] = tacc;
    }
    arg[o] = best;
}
