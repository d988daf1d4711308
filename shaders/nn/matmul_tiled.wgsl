// Strided matrix product, workgroup-tiled for hardware GPUs: C = A B (+ C if accumulate)
// (+ D if add), with the strides, offsets and bindings of matmul.wgsl:
//   A(m, k) = a[a_off + m a_sm + k a_sk], B(k, n) = b[b_off + k b_sk + n b_sn],
//   C [m, n] row-major at c[c_off], D [m, n] row-major. Entry point: main.
// Used for dW += x^T dz and dx += dz W^T (+ dy). Tiling as linear_tiled.wgsl: 64 x 64 outputs
// per workgroup of 16 x 16, 16-wide steps of k staged in workgroup memory; the A tile is read
// along whichever of m and k is contiguous, so both products read memory in order. Workgroup z
// is the split of k (matmul_dims.wgsl).
// CPU reference: the products of nn::ref_cpu::linear_backward.

// The uniform struct MatmulDims is matmul_dims.wgsl, prepended (nn::ops::linear).
@group(0) @binding(0) var<storage, read_write> c: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> dadd: array<f32>;
@group(0) @binding(4) var<uniform> d: MatmulDims;

const WG: u32 = 16u;
const TS: u32 = 64u;
const TK: u32 = 16u;

var<workgroup> sa: array<f32, 1024>;
var<workgroup> sb: array<f32, 1024>;

@compute @workgroup_size(WG, WG)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m0 = wid.y * TS;
    let n0 = wid.x * TS;
    let li = lid.y * WG + lid.x;
    var acc: array<array<f32, 4>, 4>;
    let kb0 = wid.z * d.k_split;
    let ke = min(kb0 + d.k_split, d.k);
    for (var k0 = kb0; k0 < ke; k0 += TK) {
        for (var e = 0u; e < 4u; e++) {
            let idx = li + e * WG * WG;
            // A tile [TS][TK]: consecutive invocations step along m when m is contiguous.
            var r = idx / TK;
            var kk = idx % TK;
            if d.a_sm == 1u {
                r = idx % TS;
                kk = idx / TS;
            }
            let m = m0 + r;
            let ka = k0 + kk;
            var v = 0.0;
            if m < d.m && ka < ke {
                v = a[d.a_off + m * d.a_sm + ka * d.a_sk];
            }
            sa[r * TK + kk] = v;
            // B tile [TK][TS]: along n when n is contiguous, else along k.
            var kb = idx / TS;
            var nb = idx % TS;
            if d.b_sn != 1u {
                kb = idx % TK;
                nb = idx / TK;
            }
            let kg = k0 + kb;
            let n = n0 + nb;
            var w = 0.0;
            if kg < ke && n < d.n {
                w = b[d.b_off + kg * d.b_sk + n * d.b_sn];
            }
            sb[kb * TS + nb] = w;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var bv: array<f32, 4>;
            for (var j = 0u; j < 4u; j++) {
                bv[j] = sb[kk * TS + lid.x + WG * j];
            }
            for (var i = 0u; i < 4u; i++) {
                let av = sa[(lid.y + WG * i) * TK + kk];
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] = fma(av, bv[j], acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        let m = m0 + lid.y + WG * i;
        for (var j = 0u; j < 4u; j++) {
            let n = n0 + lid.x + WG * j;
            if m < d.m && n < d.n {
                let o = d.c_off + (wid.z * d.m + m) * d.n + n;
                var v = acc[i][j];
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
}
