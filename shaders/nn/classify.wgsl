// Classification losses and their gradients with respect to the logits.
//   cross_entropy: row r of logits [rows, cols = K], label[r] (a class index stored as f32):
//     item_loss[r] = scale (logsumexp(z_r) - z_r[label]), dz = scale (softmax(z_r) - onehot);
//     the host folds 1 / ln K into `scale` when asked.
//   focal: element i of logits [rows, cols], label[i] in {0, 1}, pt = sigmoid((2y - 1) z),
//     a_t = y alpha + (1 - y)(1 - alpha): item_loss[i] = -scale a_t (1 - pt)^gamma ln pt,
//     dz = -scale a_t (2y - 1) (1 - pt)^gamma ((1 - pt) - gamma pt ln pt).
// Summing item_loss (reduce.wgsl) gives the loss. Entry points: cross_entropy, focal.
// CPU reference: nn::ref_cpu::{cross_entropy, focal_bce}.

struct ClassifyDims {
    rows: u32,
    cols: u32,
    pad0: u32,
    pad1: u32,
    alpha: f32,
    gamma: f32,
    scale: f32,
    pad2: f32,
}

@group(0) @binding(0) var<storage, read_write> dz: array<f32>;
@group(0) @binding(1) var<storage, read_write> item_loss: array<f32>;
@group(0) @binding(2) var<storage, read> z: array<f32>;
@group(0) @binding(3) var<storage, read> label: array<f32>;
@group(0) @binding(4) var<uniform> d: ClassifyDims;

const WG: u32 = 64u;

@compute @workgroup_size(WG)
fn cross_entropy(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if r >= d.rows {
        return;
    }
    let base = r * d.cols;
    var zmax = z[base];
    for (var j = 1u; j < d.cols; j++) {
        zmax = max(zmax, z[base + j]);
    }
    var sum = 0.0;
    for (var j = 0u; j < d.cols; j++) {
        sum += exp(z[base + j] - zmax);
    }
    let lse = zmax + log(sum);
    let k = u32(label[r]);
    item_loss[r] = d.scale * (lse - z[base + k]);
    for (var j = 0u; j < d.cols; j++) {
        let p = exp(z[base + j] - lse);
        dz[base + j] = d.scale * (p - select(0.0, 1.0, j == k));
    }
}

// ln(sigmoid(u)) without overflow.
fn log_sigmoid(u: f32) -> f32 {
    return min(u, 0.0) - log(1.0 + exp(-abs(u)));
}

@compute @workgroup_size(WG)
fn focal(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= d.rows * d.cols {
        return;
    }
    let y = label[i];
    let sg = 2.0 * y - 1.0;
    let lpt = log_sigmoid(sg * z[i]);
    let pt = exp(lpt);
    let at = y * d.alpha + (1.0 - y) * (1.0 - d.alpha);
    let mod_ = pow(max(1.0 - pt, 0.0), d.gamma);
    item_loss[i] = -d.scale * at * mod_ * lpt;
    dz[i] = -d.scale * at * sg * mod_ * ((1.0 - pt) - d.gamma * pt * lpt);
}
