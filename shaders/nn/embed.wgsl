// Sinusoidal embedding of a scalar per row (time), with its tangent.
//   f_j = scale max_period^(-j / half); e[r, j] = sin(s_r f_j), e[r, half + j] = cos(s_r f_j);
//   te = ts_r d e / d s. Shapes: e, te [rows, 2 half]; s, ts [rows, 1]. Entry point: forward.
// Backward in embed_backward.wgsl. CPU reference: nn::ref_cpu::embed_forward.

struct EmbedDims {
    rows: u32,
    half: u32,
    tangent: u32,
    pad0: u32,
    max_period: f32,
    scale: f32,
    pad1: f32,
    pad2: f32,
}

@group(0) @binding(0) var<storage, read_write> e: array<f32>;
@group(0) @binding(1) var<storage, read_write> te: array<f32>;
@group(0) @binding(2) var<storage, read> s: array<f32>;
@group(0) @binding(3) var<storage, read> ts: array<f32>;
@group(0) @binding(4) var<uniform> d: EmbedDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= d.rows {
        return;
    }
    let sv = s[r];
    let base = r * 2u * d.half;
    for (var j = 0u; j < d.half; j++) {
        let f = d.scale * exp(-log(d.max_period) * f32(j) / f32(d.half));
        let a = sv * f;
        e[base + j] = sin(a);
        e[base + d.half + j] = cos(a);
        if d.tangent != 0u {
            te[base + j] = ts[r] * f * cos(a);
            te[base + d.half + j] = -ts[r] * f * sin(a);
        }
    }
}
