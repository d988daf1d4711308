// Backward of the fused linear layer, first half: through the activation and into the bias.
//   dz = dy * act'(z); db += sum over rows of dz.
// Shapes: dz, dy, z [rows, out]; db [out] at grads[b_off]. Entry point: act_bias. One invocation
// per column sums its rows in order, so the bias gradient is deterministic. The weight and input
// gradients are matmul.wgsl products of dz. CPU reference: nn::ref_cpu::linear_backward.

struct ActGradDims {
    rows: u32,
    out: u32,
    act: u32,
    b_off: u32,
}

@group(0) @binding(0) var<storage, read_write> dz: array<f32>;
@group(0) @binding(1) var<storage, read_write> grads: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read> z: array<f32>;
@group(0) @binding(4) var<uniform> d: ActGradDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn act_bias(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n = gid.x;
    if n >= d.out {
        return;
    }
    var sum = 0.0;
    for (var m = 0u; m < d.rows; m++) {
        let o = m * d.out + n;
        let g = dy[o] * act_deriv(d.act, z[o]);
        dz[o] = g;
        sum += g;
    }
    grads[d.b_off + n] += sum;
}
