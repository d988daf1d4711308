// Residual add: y = a + b, element-wise. The op is linear, so its tangent ty = ta + tb is this
// same kernel on the tangents, and its backward (da += dy, db += dy) is columns.wgsl in
// accumulate mode. Shapes: y, a, b [rows, cols] flattened to n = rows cols. Entry point: main.
// CPU reference: nn::ref_cpu::add.

struct AddDims {
    n: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> y: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<uniform> d: AddDims;

const WG: u32 = 256u;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = (wid.y * nw.x + wid.x) * WG + lid;
    if i >= d.n {
        return;
    }
    y[i] = a[i] + b[i];
}
