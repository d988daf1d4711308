// Column-block copy between row-major matrices, the one primitive behind concatenation and split
// along features and their tangents and backwards:
//   dst[r, dst_off + j] = src[r, src_off + j]            (accumulate = 0)
//   dst[r, dst_off + j] += src[r, src_off + j]           (accumulate = 1)
// for r < rows, j < width. Shapes: dst [rows, dst_cols], src [rows, src_cols]. Concat writes each
// part into its block of the wide matrix; split reads each block out; the backward of either is
// the other in accumulate mode, and residual add's backward is a full-width accumulate.
// Entry point: main. CPU reference: nn::ref_cpu::{concat, split, columns}.

struct ColumnDims {
    rows: u32,
    width: u32,
    src_cols: u32,
    src_off: u32,
    dst_cols: u32,
    dst_off: u32,
    accumulate: u32,
    pad0: u32,
}

@group(0) @binding(0) var<storage, read_write> dst: array<f32>;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<uniform> d: ColumnDims;

const WG: u32 = 256u;

@compute @workgroup_size(WG)
fn main(
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nw: vec3<u32>,
) {
    let i = (wid.y * nw.x + wid.x) * WG + lid;
    if i >= d.rows * d.width {
        return;
    }
    let r = i / d.width;
    let j = i % d.width;
    let o = r * d.dst_cols + d.dst_off + j;
    let v = src[r * d.src_cols + d.src_off + j];
    if d.accumulate != 0u {
        dst[o] += v;
    } else {
        dst[o] = v;
    }
}
