// Fused linear + bias + activation with tangent, workgroup-tiled for hardware GPUs (any widths):
//   z = x W + b, y = act(z) (+ x if residual), ty = act'(z) * (tx W) (+ tx if residual).
// Shapes and bindings as linear.wgsl. Entry point: forward. A workgroup of 16 x 16 invocations
// computes a 64 x 64 output tile: per 16-wide step of k it stages the x (and tx) tile [64, 16]
// and the weight tile [16, 64] in workgroup memory (zero padded past the edges), then each
// invocation accumulates rows ly + 16 i and columns lx + 16 j (i, j < 4), so a warp's reads of
// the weight tile are consecutive and its stores coalesce. CPU reference:
// nn::ref_cpu::linear_forward.

// The uniform struct LinearDims is linear_dims.wgsl, prepended (nn::ops::linear).
@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read_write> z: array<f32>;
@group(0) @binding(2) var<storage, read_write> ty: array<f32>;
@group(0) @binding(3) var<storage, read> x: array<f32>;
@group(0) @binding(4) var<storage, read> tx: array<f32>;
@group(0) @binding(5) var<storage, read> params: array<f32>;
@group(0) @binding(6) var<uniform> d: LinearDims;

const WG: u32 = 16u;
const TS: u32 = 64u;
const TK: u32 = 16u;

var<workgroup> sx: array<f32, 1024>;
var<workgroup> stx: array<f32, 1024>;
var<workgroup> sw: array<f32, 1024>;

@compute @workgroup_size(WG, WG)
fn forward(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m0 = wid.y * TS;
    let n0 = wid.x * TS;
    let li = lid.y * WG + lid.x;
    var acc: array<array<f32, 4>, 4>;
    var tacc: array<array<f32, 4>, 4>;
    for (var k0 = 0u; k0 < d.inp; k0 += TK) {
        for (var e = 0u; e < 4u; e++) {
            let idx = li + e * WG * WG;
            // x tile [TS rows][TK]: consecutive invocations read consecutive k of one row.
            let m = m0 + idx / TK;
            let k = k0 + idx % TK;
            var v = 0.0;
            var tv = 0.0;
            if m < d.rows && k < d.inp {
                v = x[m * d.inp + k];
                if d.tangent != 0u {
                    tv = tx[m * d.inp + k];
                }
            }
            sx[idx] = v;
            stx[idx] = tv;
            // Weight tile [TK][TS]: consecutive invocations read consecutive columns.
            let kw = k0 + idx / TS;
            let n = n0 + idx % TS;
            var w = 0.0;
            if kw < d.inp && n < d.out {
                w = params[d.w_off + kw * d.out + n];
            }
            sw[idx] = w;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var wv: array<f32, 4>;
            for (var j = 0u; j < 4u; j++) {
                wv[j] = sw[kk * TS + lid.x + WG * j];
            }
            for (var i = 0u; i < 4u; i++) {
                let r = (lid.y + WG * i) * TK + kk;
                let xv = sx[r];
                let txv = stx[r];
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] = fma(xv, wv[j], acc[i][j]);
                    tacc[i][j] = fma(txv, wv[j], tacc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        let m = m0 + lid.y + WG * i;
        for (var j = 0u; j < 4u; j++) {
            let n = n0 + lid.x + WG * j;
            if m < d.rows && n < d.out {
                let o = m * d.out + n;
                let zv = acc[i][j] + params[d.b_off + n];
                var yv = act_eval(d.act, zv);
                if d.residual != 0u {
                    yv += x[m * d.inp + n];
                }
                z[o] = zv;
                y[o] = yv;
                if d.tangent != 0u {
                    var tv = act_deriv(d.act, zv) * tacc[i][j];
                    if d.residual != 0u {
                        tv += tx[m * d.inp + n];
                    }
                    ty[o] = tv;
                }
            }
        }
    }
}
