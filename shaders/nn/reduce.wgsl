// Deterministic sum of a vector (or of its squares) by one workgroup, into out[index].
// Shapes: inp [n]; out [>= index + 1]. Entry point: main (dispatch exactly one workgroup).
// Used for the loss total and the squared global gradient norm. CPU reference: a plain sum
// (the order differs, so tests compare with a tolerance).

struct ReduceDims {
    n: u32,
    square: u32,
    index: u32,
    pad0: u32,
}

@group(0) @binding(0) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<storage, read> inp: array<f32>;
@group(0) @binding(2) var<uniform> d: ReduceDims;

const WG: u32 = 256u;

var<workgroup> part: array<f32, WG>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_index) lid: u32) {
    var s = 0.0;
    for (var i = lid; i < d.n; i += WG) {
        let v = inp[i];
        s += select(v, v * v, d.square != 0u);
    }
    part[lid] = s;
    workgroupBarrier();
    for (var half = WG / 2u; half > 0u; half /= 2u) {
        if lid < half {
            part[lid] += part[lid + half];
        }
        workgroupBarrier();
    }
    if lid == 0u {
        out[d.index] = part[0];
    }
}
