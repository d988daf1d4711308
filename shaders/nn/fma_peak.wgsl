// Peak FMA rate microbenchmark: each invocation runs CHAINS = 8 independent FMA chains (two vec4)
// for `iters` rounds and stores their sum (so nothing is dead code).
// FLOPs = 2 CHAINS iters invocations.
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

// Eight named chains (not an array): llvmpipe keeps dynamically indexed arrays in memory.
@compute @workgroup_size(WG)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let seed = f32(gid.x % 7u) * 1e-3;
    var a = vec4<f32>(seed, seed + 1e-4, seed + 2e-4, seed + 3e-4);
    var b = a + vec4<f32>(4e-4);
    // x -> x * 0.999 + 1e-3 stays bounded, so the value is finite after any number of rounds.
    for (var i = 0u; i < d.iters; i++) {
        a = fma(a, vec4<f32>(0.999), vec4<f32>(1e-3));
        b = fma(b, vec4<f32>(0.999), vec4<f32>(1e-3));
    }
    out[gid.x] = dot(a + b, vec4<f32>(1.0));
}
