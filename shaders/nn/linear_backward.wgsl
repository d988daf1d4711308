// Backward of the fused linear layer, first half: through the activation and into the bias.
//   dz = dy * act'(z); db += sum over rows of dz.
// Shapes: dz, dy, z [rows, out]; db [out] at grads[b_off]. Entry point: act_bias. Workgroup
// (x, y) covers WG columns of the rows [y split, (y + 1) split), so a tall input fills the
// device; each invocation sums its column's rows in order and adds the sum into db (one split)
// or writes it as split y's partial at grads[b_off + y out] (several splits: grads is then the
// partials' buffer, and split_sum.wgsl adds them in split order), so the bias gradient is
// deterministic. The weight and input gradients are matmul.wgsl products of dz. The activation
// is the constant ACT (an nn::Activation code) that nn::ops::linear prepends, one pipeline per
// activation: on a CPU adapter a switch on a uniform evaluates every case. CPU reference:
// nn::ref_cpu::linear_backward.

struct ActGradDims {
    rows: u32,
    out: u32,
    b_off: u32,
    split: u32,
    accumulate: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> dz: array<f32>;
@group(0) @binding(1) var<storage, read_write> grads: array<f32>;
@group(0) @binding(2) var<storage, read> dy: array<f32>;
@group(0) @binding(3) var<storage, read> z: array<f32>;
@group(0) @binding(4) var<uniform> d: ActGradDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn act_bias(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let n = gid.x;
    if n >= d.out {
        return;
    }
    let m0 = wid.y * d.split;
    let m1 = min(m0 + d.split, d.rows);
    var sum = 0.0;
    for (var m = m0; m < m1; m++) {
        let o = m * d.out + n;
        let g = dy[o] * act_deriv(ACT, z[o]);
        dz[o] = g;
        sum += g;
    }
    let o = d.b_off + wid.y * d.out + n;
    if d.accumulate != 0u {
        sum += grads[o];
    }
    grads[o] = sum;
}
