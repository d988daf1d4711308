// Masked mean or max pooling over sets (DeepSets / PointNet), with tangent.
//   mean: y[s, c] = sum_n m[s, n] x[s n, c] / max(sum_n m, 1);
//   max:  y[s, c] = x[s n*, c] at the first masked n* of largest value (0 for an empty set);
//   ty uses the same weights (mean) or the same n* (max); arg[s, c] = n* (or N if empty).
// Shapes: x, tx [sets N, cols]; mask [sets, N] (1 keep, 0 drop); y, ty [sets, cols]; arg (u32)
// [sets, cols]. Entry point: forward. Backward in pool_backward.wgsl. CPU reference:
// nn::ref_cpu::pool_forward.

struct PoolDims {
    sets: u32,
    n: u32,
    cols: u32,
    max_mode: u32,
    tangent: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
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
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= d.sets * d.cols {
        return;
    }
    let s = i / d.cols;
    let c = i % d.cols;
    var acc = 0.0;
    var tacc = 0.0;
    var count = 0.0;
    var best = d.n;
    for (var n = 0u; n < d.n; n++) {
        if mask[s * d.n + n] == 0.0 {
            continue;
        }
        let o = (s * d.n + n) * d.cols + c;
        if d.max_mode != 0u {
            if best == d.n || x[o] > acc {
                best = n;
                acc = x[o];
            }
        } else {
            acc += x[o];
            if d.tangent != 0u {
                tacc += tx[o];
            }
            count += 1.0;
        }
    }
    if d.max_mode != 0u {
        arg[i] = best;
        if best == d.n {
            acc = 0.0;
        } else if d.tangent != 0u {
            tacc = tx[(s * d.n + best) * d.cols + c];
        }
    } else {
        let k = max(count, 1.0);
        acc /= k;
        tacc /= k;
    }
    y[i] = acc;
    if d.tangent != 0u {
        ty[i] = tacc;
    }
}
