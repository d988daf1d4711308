// Weighted pairwise logistic ranking loss over candidate sets (paper eq. for L_e):
//   w_ij = |s_i - s_j| (min(g_i, g_j) if gated), u_ij = -sign(s_i - s_j)(gamma_i - gamma_j),
//   set_loss[s] = scale sum_{i<j} w_ij softplus(u_ij) / sum_{i<j} w_ij (0 when no pair weighs),
//   dgamma the matching gradient (written, not accumulated).
// Shapes: dgamma, gamma, s, g [sets, n]; set_loss [sets]. Entry point: main (one invocation per
// set, pairs in order: deterministic). CPU reference: nn::ref_cpu::rank_loss.

struct RankDims {
    sets: u32,
    n: u32,
    gated: u32,
    pad0: u32,
    scale: f32,
    pad1: f32,
    pad2: f32,
    pad3: f32,
}

@group(0) @binding(0) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(1) var<storage, read_write> set_loss: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
@group(0) @binding(3) var<storage, read> s: array<f32>;
@group(0) @binding(4) var<storage, read> g: array<f32>;
@group(0) @binding(5) var<uniform> d: RankDims;

const WG: u32 = 64u;

fn weight(a: u32, b: u32) -> f32 {
    var w = abs(s[a] - s[b]);
    if d.gated != 0u {
        w *= min(g[a], g[b]);
    }
    return w;
}

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let si = gid.x;
    if si >= d.sets {
        return;
    }
    let base = si * d.n;
    var wsum = 0.0;
    for (var i = 0u; i < d.n; i++) {
        dgamma[base + i] = 0.0;
        for (var j = i + 1u; j < d.n; j++) {
            wsum += weight(base + i, base + j);
        }
    }
    if wsum <= 0.0 {
        set_loss[si] = 0.0;
        return;
    }
    let k = d.scale / wsum;
    var loss = 0.0;
    for (var i = 0u; i < d.n; i++) {
        for (var j = i + 1u; j < d.n; j++) {
            let w = weight(base + i, base + j);
            let sg = sign(s[base + i] - s[base + j]);
            let u = -sg * (gamma[base + i] - gamma[base + j]);
            loss += w * (max(u, 0.0) + log(1.0 + exp(-abs(u))));
            let sig = 1.0 / (1.0 + exp(-u));
            dgamma[base + i] -= k * w * sg * sig;
            dgamma[base + j] += k * w * sg * sig;
        }
    }
    set_loss[si] = k * loss;
}
