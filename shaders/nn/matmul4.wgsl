// vec4 fast paths of the backward products (all widths multiples of 4, offsets multiples of 4):
//   dw: C[i, o] (+)= sum_b a[b, i] b[b, o]      (dW += x^T dz; a = x [k, m], b = dz [k, n])
//   dx: C[r, i] = sum_o a[r, o] b[i, o] (+ D)    (dx = dz W^T (+ dy); a = dz [m, k], b = W [n, k])
// with m, n, k, accumulate, b_off, c_off, add of MatmulDims (the strides are implied). Entry
// points: dw, dx. Each invocation owns a 4 x 4 block; k is summed in order (deterministic), dw
// over the split of k that workgroup z names (matmul_dims.wgsl).
// CPU reference: nn::ref_cpu::linear_backward.

// The uniform struct MatmulDims is matmul_dims.wgsl, prepended (nn::ops::linear).
@group(0) @binding(0) var<storage, read_write> c: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> dadd: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> d: MatmulDims;

const WG_X: u32 = 16u;
const WG_Y: u32 = 4u;

fn put(o: u32, v: vec4<f32>) {
    var r = v;
    if d.accumulate != 0u {
        r += c[o];
    }
    c[o] = r;
}

@compute @workgroup_size(WG_X, WG_Y)
fn dw(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n4 = d.n / 4u;
    let m4 = d.m / 4u;
    let q = gid.x;
    let p = gid.y;
    if q >= n4 || p >= m4 {
        return;
    }
    var c0 = vec4(0.0);
    var c1 = vec4(0.0);
    var c2 = vec4(0.0);
    var c3 = vec4(0.0);
    let k0 = gid.z * d.k_split;
    let k1 = min(k0 + d.k_split, d.k);
    for (var k = k0; k < k1; k++) {
        let av = a[k * m4 + p];
        let bv = b[k * n4 + q];
        c0 = fma(vec4(av.x), bv, c0);
        c1 = fma(vec4(av.y), bv, c1);
        c2 = fma(vec4(av.z), bv, c2);
        c3 = fma(vec4(av.w), bv, c3);
    }
    let o = d.c_off / 4u + gid.z * m4 * 4u * n4 + 4u * p * n4 + q;
    put(o, c0);
    put(o + n4, c1);
    put(o + 2u * n4, c2);
    put(o + 3u * n4, c3);
}

fn dots(av: vec4<f32>, w0: vec4<f32>, w1: vec4<f32>, w2: vec4<f32>, w3: vec4<f32>) -> vec4<f32> {
    return vec4(dot(av, w0), dot(av, w1), dot(av, w2), dot(av, w3));
}

fn put_row(m: u32, n4: u32, q: u32, v: vec4<f32>) {
    if m >= d.m {
        return;
    }
    var r = v;
    if d.add != 0u {
        r += dadd[m * n4 + q];
    }
    put(d.c_off / 4u + m * n4 + q, r);
}

@compute @workgroup_size(WG_X, WG_Y)
fn dx(@builtin(global_invocation_id) gid: vec3<u32>) {
    let n4 = d.n / 4u;
    let k4 = d.k / 4u;
    let q = gid.x;
    if q >= n4 {
        return;
    }
    let m0 = gid.y * 4u;
    let last = d.m - 1u;
    let r0 = min(m0, last) * k4;
    let r1 = min(m0 + 1u, last) * k4;
    let r2 = min(m0 + 2u, last) * k4;
    let r3 = min(m0 + 3u, last) * k4;
    let wb = d.b_off / 4u + 4u * q * k4;
    var c0 = vec4(0.0);
    var c1 = vec4(0.0);
    var c2 = vec4(0.0);
    var c3 = vec4(0.0);
    for (var kq = 0u; kq < k4; kq++) {
        let w0 = b[wb + kq];
        let w1 = b[wb + k4 + kq];
        let w2 = b[wb + 2u * k4 + kq];
        let w3 = b[wb + 3u * k4 + kq];
        c0 += dots(a[r0 + kq], w0, w1, w2, w3);
        c1 += dots(a[r1 + kq], w0, w1, w2, w3);
        c2 += dots(a[r2 + kq], w0, w1, w2, w3);
        c3 += dots(a[r3 + kq], w0, w1, w2, w3);
    }
    put_row(m0, n4, q, c0);
    put_row(m0 + 1u, n4, q, c1);
    put_row(m0 + 2u, n4, q, c2);
    put_row(m0 + 3u, n4, q, c3);
}
