// Peak FMA rate microbenchmark: each invocation runs CHAINS independent FMA chains for `iters`
// rounds and stores their sum (so nothing is dead code). FLOPs = 2 CHAINS iters invocations.
// Shapes: out [invocations]. Entry point: main. CPU reference: nn::bench::fma_peak_cpu (the value
// each invocation must store).

struct FmaDims {
    iters: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

@group(0) @binding(0) var<storage, read_write> out: array<f32>;
@group(0) @binding(1) var<uniform> d: FmaDims;

const WG: u32 = 64u;
const CHAINS: u32 = 8u;

@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let seed = f32(gid.x % 7u) * 1e-3;
    var a: array<f32, CHAINS>;
    for (var c = 0u; c < CHAINS; c++) {
        a[c] = seed + f32(c) * 1e-4;
    }
    // x -> x * 0.999 + 1e-3 stays bounded, so the value is finite after any number of rounds.
    for (var i = 0u; i < d.iters; i++) {
        for (var c = 0u; c < CHAINS; c++) {
            a[c] = fma(a[c], 0.999, 1e-3);
        }
    }
    var s = 0.0;
    for (var c = 0u; c < CHAINS; c++) {
        s += a[c];
    }
    out[gid.x] = s;
}
