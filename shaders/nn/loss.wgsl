// Per-row regression losses and their gradients, with optional adaptive weighting.
//   e_r = sum_j g(y - t), g = d^2 (MSE, kind 0) or |d| (L1, kind 1);
//   w_r = 1 / (e_r + c)^p, held constant (stop-gradient; p = 0 gives w = 1);
//   row_loss[r] = scale w_r e_r, dy[r, j] = scale w_r g'(y - t).
// Shapes: dy, y, tgt (the target) [rows, cols]; row_loss [rows]. Entry point: per_row. Summing row_loss
// (reduce.wgsl) gives the loss. CPU reference: nn::ref_cpu::regression_loss.

// The uniform struct LossDims is loss_dims.wgsl, prepended (nn::ops::loss).
@group(0) @binding(0) var<storage, read_write> dy: array<f32>;
@group(0) @binding(1) var<storage, read_write> row_loss: array<f32>;
@group(0) @binding(2) var<storage, read> y: array<f32>;
@group(0) @binding(3) var<storage, read> tgt: array<f32>;
@group(0) @binding(4) var<uniform> d: LossDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn per_row(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= d.rows {
        return;
    }
    let base = r * d.cols;
    var e = 0.0;
    for (var j = 0u; j < d.cols; j++) {
        let diff = y[base + j] - tgt[base + j];
        e += select(diff * diff, abs(diff), d.kind == 1u);
    }
    var w = 1.0;
    if d.p != 0.0 {
        w = pow(e + d.c, -d.p);
    }
    let s = d.scale * w;
    row_loss[r] = s * e;
    for (var j = 0u; j < d.cols; j++) {
        let diff = y[base + j] - tgt[base + j];
        dy[base + j] = s * select(2.0 * diff, sign(diff), d.kind == 1u);
    }
}
