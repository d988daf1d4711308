// The MeanFlow target and the regression loss in one kernel (a fused tail of the training
// step: scaled_add.wgsl then loss.wgsl, without the target written in between):
//   t = v - h_r tu (stop-gradient), d = u - t, e_r = sum_j g(d), g = d^2 (MSE) or |d| (L1),
//   w_r = 1 / (e_r + c)^p (constant), row_loss[r] = scale w_r e_r, du[r, j] = scale w_r g'(d).
// Shapes: du, u, tu, v [rows, cols]; h, row_loss [rows]. Entry point: main (one invocation per
// row; with p != 0 the first pass leaves g'(d) in du and the second scales it). CPU reference:
// nn::ref_cpu::meanflow_loss.

// The uniform struct LossDims is loss_dims.wgsl, prepended (nn::ops::meanflow_loss).
@group(0) @binding(0) var<storage, read_write> du: array<f32>;
@group(0) @binding(1) var<storage, read_write> row_loss: array<f32>;
@group(0) @binding(2) var<storage, read> u: array<f32>;
@group(0) @binding(3) var<storage, read> tu: array<f32>;
@group(0) @binding(4) var<storage, read> v: array<f32>;
@group(0) @binding(5) var<storage, read> h: array<f32>;
@group(0) @binding(6) var<uniform> d: LossDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= d.rows {
        return;
    }
    let base = r * d.cols;
    let hr = h[r];
    let l1 = d.kind == 1u;
    // Without the adaptive weight the gradient is final on the first pass.
    var s = d.scale;
    if d.p != 0.0 {
        s = 1.0;
    }
    var e = 0.0;
    for (var j = 0u; j < d.cols; j++) {
        let o = base + j;
        let diff = u[o] - (v[o] - hr * tu[o]);
        e += select(diff * diff, abs(diff), l1);
        du[o] = s * select(2.0 * diff, sign(diff), l1);
    }
    var w = 1.0;
    if d.p != 0.0 {
        w = pow(e + d.c, -d.p);
        let sw = d.scale * w;
        for (var j = 0u; j < d.cols; j++) {
            du[base + j] *= sw;
        }
    }
    row_loss[r] = d.scale * w * e;
}
