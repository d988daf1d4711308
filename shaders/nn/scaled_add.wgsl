// Row-scaled add: out[r, j] = a[r, j] + alpha s[r] b[r, j].
// Shapes: out, a, b [rows, cols]; s [rows]. Entry point: main. Used for the stop-gradient
// MeanFlow target u = v - (t - r) du/dt (a plain residual add is add.wgsl). CPU reference:
// nn::ref_cpu::scaled_add.

struct ScaledAddDims {
    rows: u32,
    cols: u32,
    alpha: f32,
    pad0: u32,
}

@group(0) @binding(0) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> s: array<f32>;
@group(0) @binding(3) var<storage, read> b: array<f32>;
@group(0) @binding(4) var<uniform> d: ScaledAddDims;

const WG: u32 = 256u;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = (wid.y * nw.x + wid.x) * WG + lid;
    if i >= d.rows * d.cols {
        return;
    }
    out[i] = a[i] + d.alpha * s[i / d.cols] * b[i];
}
