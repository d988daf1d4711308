// Strided matrix product for the backward pass: C = A B (+ C if accumulate) (+ D if add).
//   A(m, k) = a[a_off + m a_sm + k a_sk], B(k, n) = b[b_off + k b_sk + n b_sn],
//   C [m, n] row-major at c[c_off], D [m, n] row-major. Entry point: main.
// Used for dW += x^T dz and dx = dz W^T (+ dy for a residual layer). Each invocation owns one
// column n for ROWS rows, summing k in order (deterministic); workgroup z is the split of k
// (matmul_dims.wgsl). CPU reference: the products of nn::ref_cpu::linear_backward.

// The uniform struct MatmulDims is matmul_dims.wgsl, prepended (nn::ops::linear).
@group(0) @binding(0) var<storage, read_write> c: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> dadd: array<f32>;
@group(0) @binding(4) var<uniform> d: MatmulDims;

const WG: u32 = 64u;
const ROWS: u32 = 8u;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let n = gid.x;
    if n >= d.n {
        return;
    }
    let m0 = wid.y * ROWS;
    var base: array<u32, ROWS>;
    var acc: array<f32, ROWS>;
    for (var r = 0u; r < ROWS; r++) {
        base[r] = d.a_off + min(m0 + r, d.m - 1u) * d.a_sm;
        acc[r] = 0.0;
    }
    let bn = d.b_off + n * d.b_sn;
    let k0 = wid.z * d.k_split;
    let k1 = min(k0 + d.k_split, d.k);
    for (var k = k0; k < k1; k++) {
        let bv = b[bn + k * d.b_sk];
        let ak = k * d.a_sk;
        for (var r = 0u; r < ROWS; r++) {
            acc[r] = fma(a[base[r] + ak], bv, acc[r]);
        }
    }
    for (var r = 0u; r < ROWS; r++) {
        let m = m0 + r;
        if m < d.m {
            let o = d.c_off + (wid.z * d.m + m) * d.n + n;
            var v = acc[r];
            if d.add != 0u {
                v += dadd[m * d.n + n];
            }
            if d.accumulate != 0u {
                v += c[o];
            }
            c[o] = v;
        }
    }
}
