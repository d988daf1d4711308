// LayerNorm over features with affine gain and bias, and its tangent.
//   xh = (x - mean) rstd, rstd = 1 / sqrt(var + eps); y = xh g + b;
//   ty = g rstd (tx - mean(tx) - xh mean(tx xh)).
// Shapes: y, ty, x, tx [rows, cols]; stats [rows, 2] (mean, rstd) saved for the backward;
// g, b [cols] at params[g_off], params[b_off]. Entry point: forward. Backward in
// layernorm_backward.wgsl. CPU reference: nn::ref_cpu::layernorm_forward.

struct NormDims {
    rows: u32,
    cols: u32,
    g_off: u32,
    b_off: u32,
    tangent: u32,
    eps: f32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read_write> ty: array<f32>;
@group(0) @binding(2) var<storage, read_write> stats: array<f32>;
@group(0) @binding(3) var<storage, read> x: array<f32>;
@group(0) @binding(4) var<storage, read> tx: array<f32>;
@group(0) @binding(5) var<storage, read> params: array<f32>;
@group(0) @binding(6) var<uniform> d: NormDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= d.rows {
        return;
    }
    let base = r * d.cols;
    let n = f32(d.cols);
    var mean = 0.0;
    for (var j = 0u; j < d.cols; j++) {
        mean += x[base + j];
    }
    mean /= n;
    var var_ = 0.0;
    for (var j = 0u; j < d.cols; j++) {
        let c = x[base + j] - mean;
        var_ += c * c;
    }
    let rstd = 1.0 / sqrt(var_ / n + d.eps);
    stats[2u * r] = mean;
    stats[2u * r + 1u] = rstd;
    var tmean = 0.0;
    var txh = 0.0;
    if d.tangent != 0u {
        for (var j = 0u; j < d.cols; j++) {
            tmean += tx[base + j];
            txh += tx[base + j] * (x[base + j] - mean) * rstd;
        }
        tmean /= n;
        txh /= n;
    }
    for (var j = 0u; j < d.cols; j++) {
        let xh = (x[base + j] - mean) * rstd;
        let g = params[d.g_off + j];
        y[base + j] = xh * g + params[d.b_off + j];
        if d.tangent != 0u {
            ty[base + j] = g * rstd * (tx[base + j] - tmean - xh * txh);
        }
    }
}
