// The uniform of every matrix-product kernel (matmul, matmul4, matmul_tiled and the generated
// dx and dW), prepended to each: the Pod twin is nn::ops::linear::MatmulDims.
// Split-K: workgroup z = s sums k in [s k_split, min((s + 1) k_split, k)) and writes its partial
// product at c_off + s m n (one split: k_split = k, z = 0); split_sum.wgsl adds the partials.

struct MatmulDims {
    m: u32,
    n: u32,
    k: u32,
    accumulate: u32,
    a_off: u32,
    a_sm: u32,
    a_sk: u32,
    b_off: u32,
    b_sk: u32,
    b_sn: u32,
    c_off: u32,
    add: u32,
    k_split: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

