// Row broadcasting and the general element-wise combination, the glue the tape needs between
// networks of different row counts:
//   repeat:          y[r, c] = x[r / k, c]                          (each row of x k times)
//   repeat_backward: dx[s, c] += sum_{i < k} dy[s k + i, c]         (rows summed in order)
//   combine:         y[r, c] (+)= (has_a ? a[r, c] : 0) + alpha (has_s ? s[r] : 1) (has_b ? b[r, c] : 0)
// Shapes: x, dx [S, C]; y, dy [S k, C] for repeat; a, b, y [R, C], s [R, 1] for combine.
// `combine` is the scaled add (a + alpha s b), its tangent, and both of its backwards
// (da += dy with has_a only; db += alpha s dy with has_b and has_s), in accumulate mode.
// Entry points: repeat, repeat_backward, combine. CPU reference: nn::ref_cpu::{repeat_rows,
// repeat_rows_backward, combine}.

struct RowDims {
    rows: u32,
    cols: u32,
    k: u32,
    flags: u32,
    alpha: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

// flags bits of combine
const HAS_A: u32 = 1u;
const HAS_S: u32 = 2u;
const HAS_B: u32 = 4u;
const ACCUMULATE: u32 = 8u;

@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> s: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<uniform> d: RowDims;

const WG: u32 = 256u;

fn flat(lid: u32, wid: vec3<u32>, nw: vec3<u32>) -> u32 {
    return (wid.y * nw.x + wid.x) * WG + lid;
}

// y = repeat(a): `rows` counts the output rows.
@compute @workgroup_size(WG)
fn repeat(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = flat(lid, wid, nw);
    if i >= d.rows * d.cols {
        return;
    }
    let r = i / d.cols;
    let c = i % d.cols;
    y[i] = a[(r / d.k) * d.cols + c];
}

// y += rows of a summed in groups of k: `rows` counts the output (grouped) rows.
@compute @workgroup_size(WG)
fn repeat_backward(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = flat(lid, wid, nw);
    if i >= d.rows * d.cols {
        return;
    }
    let r = i / d.cols;
    let c = i % d.cols;
    var sum = 0.0;
    for (var j = 0u; j < d.k; j++) {
        sum += a[(r * d.k + j) * d.cols + c];
    }
    y[i] += sum;
}

@compute @workgroup_size(WG)
fn combine(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = flat(lid, wid, nw);
    if i >= d.rows * d.cols {
        return;
    }
    var v = 0.0;
    if (d.flags & HAS_A) != 0u {
        v = a[i];
    }
    if (d.flags & HAS_B) != 0u {
        var f = d.alpha;
        if (d.flags & HAS_S) != 0u {
            f *= s[i / d.cols];
        }
        v += f * b[i];
    }
    if (d.flags & ACCUMULATE) != 0u {
        v += y[i];
    }
    y[i] = v;
}
