"""The `bench mlp` network in JAX on the same CPU, for docs/BENCHMARKS.md.

The same work as the engine's `bench mlp` (src/nn/bench.rs): a depth-D SiLU MLP of width W
(input and output W too, biases, PyTorch-style init) on B rows; its forward, its forward with
the JVP tangent along x, and the MeanFlow training step: u and du = J_x u . x by forward mode,
the stop-gradient target v - h du, the squared error summed over columns and averaged over rows,
its gradient, the global gradient norm and one AdamW update (beta 0.9/0.999, eps 1e-8, no decay,
no clipping), all jit-compiled, f32. Prints one JSON line per figure (medians of --reps).

    python3 benches/jax_mlp.py --width 256 --batch 256 --depth 4 --reps 20
"""

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp


def init(key, width, depth):
    params = []
    for _ in range(depth):
        key, k = jax.random.split(key)
        params.append((jax.random.normal(k, (width, width), jnp.float32) / jnp.sqrt(width), jnp.zeros(width, jnp.float32)))
    return params


def mlp(params, x):
    for i, (w, b) in enumerate(params):
        x = x @ w + b
        if i + 1 < len(params):
            x = jax.nn.silu(x)
    return x


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--depth", type=int, default=4)
    ap.add_argument("--reps", type=int, default=20)
    a = ap.parse_args()
    key = jax.random.PRNGKey(1)
    params = init(key, a.width, a.depth)
    x = jax.random.normal(jax.random.PRNGKey(2), (a.batch, a.width), jnp.float32)
    v, h = x, jnp.full((a.batch, 1), 0.5, jnp.float32)

    fwd = jax.jit(mlp)
    tan = jax.jit(lambda p, x: jax.jvp(lambda y: mlp(p, y), (x,), (x,)))

    def loss(p, x, v, h):
        u, du = jax.jvp(lambda y: mlp(p, y), (x,), (x,))
        target = jax.lax.stop_gradient(v - h * du)
        return jnp.mean(jnp.sum((u - target) ** 2, axis=1))

    @jax.jit
    def step(p, m, s, t, x, v, h):
        l, g = jax.value_and_grad(loss)(p, x, v, h)
        gnorm = jnp.sqrt(sum(jnp.sum(gw * gw) + jnp.sum(gb * gb) for gw, gb in g))
        lr, b1, b2, eps = 1e-4, 0.9, 0.999, 1e-8
        m = jax.tree_util.tree_map(lambda m, g: b1 * m + (1 - b1) * g, m, g)
        s = jax.tree_util.tree_map(lambda s, g: b2 * s + (1 - b2) * g * g, s, g)
        bc1, bc2 = 1 - b1**t, 1 - b2**t
        p = jax.tree_util.tree_map(lambda p, m, s: p - lr * (m / bc1) / (jnp.sqrt(s / bc2) + eps), p, m, s)
        return p, m, s, l, gnorm

    zeros = jax.tree_util.tree_map(jnp.zeros_like, params)
    state = [params, zeros, zeros]

    def run_step(t):
        p, m, s, l, g = step(state[0], state[1], state[2], float(t), x, v, h)
        state[:] = [p, m, s]
        return (l, g)

    def timed(f):
        jax.block_until_ready(f(1))
        out = []
        for i in range(a.reps):
            t0 = time.perf_counter()
            jax.block_until_ready(f(i + 2))
            out.append(time.perf_counter() - t0)
        out.sort()
        return out[len(out) // 2]

    f = timed(lambda _: fwd(params, x))
    t = timed(lambda _: tan(params, x))
    s = timed(run_step)
    macs = a.depth * a.width * a.width * a.batch
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(l.split(":", 1)[1].strip() for l in fh if l.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(json.dumps({
        "bench": "jax_mlp", "jax": jax.__version__, "cpu": cpu, "cores": os.cpu_count(),
        "width": a.width, "batch": a.batch, "depth": a.depth,
        "forward_ms": round(f * 1e3, 3), "forward_gflops": round(2 * macs / f / 1e9, 2),
        "tangent_ms": round(t * 1e3, 3), "tangent_gflops": round(4 * macs / t / 1e9, 2),
        "step_ms": round(s * 1e3, 3), "step_gflops": round(8 * macs / s / 1e9, 2),
    }))


if __name__ == "__main__":
    main()
