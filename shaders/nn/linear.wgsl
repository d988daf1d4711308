// Fused linear + bias + activation, forward with optional JVP tangent.
//   z = x W + b, y = act(z) (+ x if residual), ty = act'(z) * (tx W) (+ tx if residual).
// Shapes (row-major): x, tx [rows, inp]; W [inp, out] at params[w_off]; b [out] at params[b_off];
// y, z, ty [rows, out]. Entry point: forward. Each invocation owns one output column n for ROWS
// rows, so each weight element is read once and feeds both the value and the tangent product.
// CPU reference: nn::ref_cpu::linear_forward.

// The uniform struct LinearDims is linear_dims.wgsl, prepended (nn::ops::linear).
@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read_write> z: array<f32>;
@group(0) @binding(2) var<storage, read_write> ty: array<f32>;
@group(0) @binding(3) var<storage, read> x: array<f32>;
@group(0) @binding(4) var<storage, read> tx: array<f32>;
@group(0) @binding(5) var<storage, read> params: array<f32>;
@group(0) @binding(6) var<uniform> d: LinearDims;

const WG: u32 = 64u;
const ROWS: u32 = 8u;

@compute @workgroup_size(WG)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let n = gid.x;
    if n >= d.out {
        return;
    }
    let m0 = wid.y * ROWS;
    // Rows past the end read the last row (always valid) and are not written: no branch inside k.
    var base: array<u32, ROWS>;
    for (var r = 0u; r < ROWS; r++) {
        base[r] = min(m0 + r, d.rows - 1u) * d.inp;
    }
    let bias = params[d.b_off + n];
    var acc: array<f32, ROWS>;
    var tacc: array<f32, ROWS>;
    for (var r = 0u; r < ROWS; r++) {
        acc[r] = bias;
        tacc[r] = 0.0;
    }
    if d.tangent != 0u {
        for (var k = 0u; k < d.inp; k++) {
            let w = params[d.w_off + k * d.out + n];
            for (var r = 0u; r < ROWS; r++) {
                acc[r] = fma(x[base[r] + k], w, acc[r]);
                tacc[r] = fma(tx[base[r] + k], w, tacc[r]);
            }
        }
    } else {
        for (var k = 0u; k < d.inp; k++) {
            let w = params[d.w_off + k * d.out + n];
            for (var r = 0u; r < ROWS; r++) {
                acc[r] = fma(x[base[r] + k], w, acc[r]);
            }
        }
    }
    for (var r = 0u; r < ROWS; r++) {
        let m = m0 + r;
        if m < d.rows {
            let o = m * d.out + n;
            var yv = act_eval(d.act, acc[r]);
            if d.residual != 0u {
                yv += x[m * d.inp + n];
            }
            z[o] = acc[r];
            y[o] = yv;
            if d.tangent != 0u {
                var tv = act_deriv(d.act, acc[r]) * tacc[r];
                if d.residual != 0u {
                    tv += tx[m * d.inp + n];
                }
                ty[o] = tv;
            }
        }
    }
}
