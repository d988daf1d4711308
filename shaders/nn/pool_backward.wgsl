// Backward of masked pooling: dx[s n, c] += m[s, n] dy[s, c] / max(count, 1) (mean, with the
// count the forward left in arg) or dx[s n, c] += dy[s, c] at n = arg[s, c] only (max).
// Accumulated, like every backward. Entry points: backward_mean, backward_max. Invocation x is
// one (set, column); for mean, workgroup y walks the elements [y split, (y + 1) split) of its
// set, so tall sets fill the device; each dx element has one writer, so no atomics.
// Shapes: dx [sets N, cols]; dy, arg [sets, cols]; mask [sets, N]. CPU reference:
// nn::ref_cpu::pool_backward.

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

@group(0) @binding(0) var<storage, read_write> dx: array<f32>;
@group(0) @binding(1) var<storage, read> dy: array<f32>;
@group(0) @binding(2) var<storage, read> arg: array<u32>;
@group(0) @binding(3) var<storage, read> mask: array<f32>;
@group(0) @binding(4) var<uniform> d: PoolDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn backward_mean(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = gid.x;
    if i >= d.sets * d.cols {
        return;
    }
    let c = i % d.cols;
    let s = i / d.cols;
    let share = dy[i] / max(f32(arg[i]), 1.0);
    let n0 = wid.y * d.split;
    let n1 = min(n0 + d.split, d.n);
    for (var k = n0; k < n1; k++) {
        if mask[s * d.n + k] != 0.0 {
            let o = (s * d.n + k) * d.cols + c;
            dx[o] += share;
        }
    }
}

@compute @workgroup_size(WG)
fn backward_max(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= d.sets * d.cols {
        return;
    }
    let n = arg[i];
    if n < d.n {
        let o = ((i / d.cols) * d.n + n) * d.cols + i % d.cols;
        dx[o] += dy[i];
    }
}
