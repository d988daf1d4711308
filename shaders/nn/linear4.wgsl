// Fused linear + bias + activation with tangent, vec4 fast path (I and O multiples of 4, weight
// and bias offsets multiples of 4): the same formulas as linear.wgsl,
//   z = x W + b, y = act(z) (+ x if residual), ty = act'(z) * (tx W) (+ tx if residual).
// Shapes as linear.wgsl, viewed as vec4 along columns. Entry point: forward. Each invocation owns
// a 4-row x 4-column block: per 4 steps of k it loads 4 weight vec4 once and uses them for both
// the value and the tangent (register blocking; software adapters pay per load, not per FMA).
// CPU reference: nn::ref_cpu::linear_forward.

// Bindings, mac, act4 and dact4 are linear4_io.wgsl, prepended (nn::ops::linear).

const WG_X: u32 = 16u;
const WG_Y: u32 = 4u;

fn store(m: u32, q: u32, o4: u32, i4: u32, acc: vec4<f32>, tacc: vec4<f32>) {
    if m >= d.rows {
        return;
    }
    let o = m * o4 + q;
    var yv = act4(d.act, acc);
    if d.residual != 0u {
        yv += x[m * i4 + q];
    }
    z[o] = acc;
    y[o] = yv;
    if d.tangent != 0u {
        var tv = dact4(d.act, acc) * tacc;
        if d.residual != 0u {
            tv += tx[m * i4 + q];
        }
        ty[o] = tv;
    }
}

@compute @workgroup_size(WG_X, WG_Y)
fn forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o4 = d.out / 4u;
    let i4 = d.inp / 4u;
    let q = gid.x;
    if q >= o4 {
        return;
    }
    let m0 = gid.y * 4u;
    // Rows past the end read the last row (always valid) and are not stored.
    let last = d.rows - 1u;
    let x0 = min(m0, last) * i4;
    let x1 = min(m0 + 1u, last) * i4;
    let x2 = min(m0 + 2u, last) * i4;
    let x3 = min(m0 + 3u, last) * i4;
    let bias = params[d.b_off / 4u + q];
    var a0 = bias;
    var a1 = bias;
    var a2 = bias;
    var a3 = bias;
    var t0 = vec4(0.0);
    var t1 = vec4(0.0);
    var t2 = vec4(0.0);
    var t3 = vec4(0.0);
    let wb = d.w_off / 4u + q;
    if d.tangent != 0u {
        for (var kq = 0u; kq < i4; kq++) {
            let w = wb + 4u * kq * o4;
            let w0 = params[w];
            let w1 = params[w + o4];
            let w2 = params[w + 2u * o4];
            let w3 = params[w + 3u * o4];
            a0 = mac(a0, x[x0 + kq], w0, w1, w2, w3);
            a1 = mac(a1, x[x1 + kq], w0, w1, w2, w3);
            a2 = mac(a2, x[x2 + kq], w0, w1, w2, w3);
            a3 = mac(a3, x[x3 + kq], w0, w1, w2, w3);
            t0 = mac(t0, tx[x0 + kq], w0, w1, w2, w3);
            t1 = mac(t1, tx[x1 + kq], w0, w1, w2, w3);
            t2 = mac(t2, tx[x2 + kq], w0, w1, w2, w3);
            t3 = mac(t3, tx[x3 + kq], w0, w1, w2, w3);
        }
    } else {
        for (var kq = 0u; kq < i4; kq++) {
            let w = wb + 4u * kq * o4;
            let w0 = params[w];
            let w1 = params[w + o4];
            let w2 = params[w + 2u * o4];
            let w3 = params[w + 3u * o4];
            a0 = mac(a0, x[x0 + kq], w0, w1, w2, w3);
            a1 = mac(a1, x[x1 + kq], w0, w1, w2, w3);
            a2 = mac(a2, x[x2 + kq], w0, w1, w2, w3);
            a3 = mac(a3, x[x3 + kq], w0, w1, w2, w3);
        }
    }
    store(m0, q, o4, i4, a0, t0);
    store(m0 + 1u, q, o4, i4, a1, t1);
    store(m0 + 2u, q, o4, i4, a2, t2);
    store(m0 + 3u, q, o4, i4, a3, t3);
}
