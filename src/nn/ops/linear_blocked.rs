//! WGSL of the register-blocked linear kernels for CPU adapters, generated per blocking (the
//! forward also per [`ForwardSpec`]: activation, tangent, residual as constants): the
//! forward with tangent, dW += x^T dz and dx += dz W^T, the same formulas and bindings as
//! linear4.wgsl and matmul4.wgsl (vec4 widths only). CPU reference: nn::ref_cpu::{linear_forward,
//! linear_backward}.
//!
//! Why generated: on lavapipe (llvmpipe) a workgroup's invocations are the lanes of one SIMD
//! register and every storage load is a per-lane sequence of scalar loads with a bounds check,
//! while arithmetic costs one instruction for all lanes. So a kernel is fast when each loaded
//! value feeds many multiply-adds: each invocation holds a block of `rows` x `4 quads` outputs
//! (and their tangents) in named accumulators, and straight-line code keeps them out of
//! dynamically indexed arrays, which llvmpipe keeps in memory (a loop over an array of
//! accumulators measured 5x slower than the unrolled form). With `subgroup`, the eight lanes of a
//! subgroup share their rows: lane j loads row j's input once and `subgroupBroadcast` hands it
//! to the others (a broadcast is a register permute on llvmpipe), so an input value is loaded
//! once per subgroup instead of once per lane. That needs subgroups of exactly 8 lanes
//! (lavapipe on 256-bit SIMD); without them every lane loads its rows itself.
//!
//! Mapping: a workgroup of `wg` invocations is `wg / 8` groups of 8 lanes. Lane `l` of group `g`
//! owns output quads `(wid.x * 8 + l) * quads + c`, `c < quads`, and rows
//! `(wid.y * wg / 8 + g) * rows + r`, `r < rows`; out-of-range quads and rows are clamped on load
//! and skipped on store, so every lane stays active for the broadcasts.

use crate::nn::Activation;
use std::fmt::Write;

/// Lanes in a group: the subgroup size the broadcast variants need.
pub const LANES: usize = 8;

/// Shape of one generated kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocking {
    /// Output rows per group of 8 lanes (a multiple of 8 with `subgroup`).
    pub rows: usize,
    /// Output column quads per lane.
    pub quads: usize,
    /// Inputs shared through `subgroupBroadcast` (subgroups of exactly 8 lanes).
    pub subgroup: bool,
    /// Invocations per workgroup (a multiple of 8).
    pub wg: usize,
}

impl Blocking {
    /// Workgroups for an output of `rows` x `quads` quads.
    pub fn groups(&self, rows: usize, quads: usize) -> (u32, u32, u32) {
        let x = quads.div_ceil(LANES * self.quads);
        let y = rows.div_ceil(self.wg / LANES * self.rows);
        (x as u32, y as u32, 1)
    }

    fn label(&self) -> String {
        format!("{}x{}{}", self.rows, self.quads, if self.subgroup { " subgroup" } else { "" })
    }

    fn check(&self) {
        assert!(self.rows > 0 && self.quads > 0 && self.wg % LANES == 0 && self.wg > 0, "{self:?}");
        assert!(!self.subgroup || self.rows % LANES == 0, "subgroup blocks share 8-row groups: {self:?}");
    }

    /// The entry point's header: lane `l` and group `g` from subgroup builtins, or from the
    /// local index when every lane loads for itself.
    fn entry(&self, name: &str) -> String {
        let wg = self.wg;
        if self.subgroup {
            format!(
                "@compute @workgroup_size({wg})\n\
                 fn {name}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(subgroup_id) g: u32, \
                 @builtin(subgroup_invocation_id) l: u32) {{\n"
            )
        } else {
            format!(
                "@compute @workgroup_size({wg})\n\
                 fn {name}(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {{\n\
                 \x20   let l = li % 8u;\n\
                 \x20   let g = li / 8u;\n"
            )
        }
    }

    /// First quad of this lane and first row of its group.
    fn origin(&self) -> String {
        format!(
            "    let qb = (wid.x * 8u + l) * {q}u;\n    let m0 = (wid.y * {gs}u + g) * {r}u;\n",
            q = self.quads,
            gs = self.wg / LANES,
            r = self.rows
        )
    }
}

/// Per-row input loads of `src` (a vec4 array, row stride `stride` quads, column quad `kq`):
/// with subgroups lane l loads rows l, l + 8, ...; `row_value(r)` then names row r's vec4.
struct RowLoads {
    subgroup: bool,
    rows: usize,
}

impl RowLoads {
    /// Row bases `{p}b{j}` (clamped to the last row `last`).
    fn bases(&self, p: &str, stride: &str) -> String {
        let mut s = String::new();
        if self.subgroup {
            for j in 0..self.rows / LANES {
                let _ = writeln!(s, "    let {p}b{j} = min(m0 + {}u + l, last) * {stride};", j * LANES);
            }
        } else {
            for r in 0..self.rows {
                let _ = writeln!(s, "    let {p}b{r} = min(m0 + {r}u, last) * {stride};");
            }
        }
        s
    }

    /// Loads of this step from the row bases `{base}b{j}` into `{p}l{j}` (subgroup) or `{p}{r}`.
    fn loads(&self, p: &str, base: &str, src: &str, kq: &str) -> String {
        let mut s = String::new();
        let n = if self.subgroup { self.rows / LANES } else { self.rows };
        let name = if self.subgroup { "l" } else { "" };
        for j in 0..n {
            let _ = writeln!(s, "        let {p}{name}{j} = {src}[{base}b{j} + {kq}];");
        }
        s
    }

    /// Row r's vec4 of this step.
    fn value(&self, p: &str, r: usize) -> String {
        if self.subgroup { format!("subgroupBroadcast({p}l{}, {}u)", r / LANES, r % LANES) } else { format!("{p}{r}") }
    }
}

/// What a generated forward is built for: constants, not the uniform's flags, because a CPU
/// adapter runs every side of a branch on a uniform (every activation's exp and tanh, the
/// tangent loop beside the plain one). The engine builds each one it records, once.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ForwardSpec {
    pub act: Activation,
    pub tangent: bool,
    pub residual: bool,
}

impl ForwardSpec {
    /// Number of distinct specs (the length of an index over them).
    pub const COUNT: usize = Activation::ALL.len() * 4;

    /// Every spec, in [`ForwardSpec::index`] order.
    pub fn all() -> impl Iterator<Item = ForwardSpec> {
        Activation::ALL.into_iter().flat_map(|act| {
            [(false, false), (false, true), (true, false), (true, true)].map(|(tangent, residual)| ForwardSpec {
                act,
                tangent,
                residual,
            })
        })
    }

    pub fn index(&self) -> usize {
        self.act.code() as usize * 4 + 2 * self.tangent as usize + self.residual as usize
    }

    fn constants(&self) -> String {
        format!(
            "const ACT: u32 = {}u;\nconst TANGENT: bool = {};\nconst RESIDUAL: bool = {};\n",
            self.act.code(),
            self.tangent,
            self.residual
        )
    }
}

/// The forward's store (linear4_io.wgsl has the bindings and the multiply-add).
const LINEAR_STORE: &str = "\
fn store(m: u32, q: u32, acc: vec4<f32>, tacc: vec4<f32>) {
    let o4 = d.out / 4u;
    if m >= d.rows || q >= o4 {
        return;
    }
    let o = m * o4 + q;
    let i = m * (d.inp / 4u) + q;
    var yv = act4(ACT, acc);
    if RESIDUAL {
        yv += x[i];
    }
    z[o] = acc;
    y[o] = yv;
    if TANGENT {
        var tv = dact4(ACT, acc) * tacc;
        if RESIDUAL {
            tv += tx[i];
        }
        ty[o] = tv;
    }
}
";

const MATMUL_BINDINGS: &str = "\
@group(0) @binding(0) var<storage, read_write> c: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> dadd: array<vec4<f32>>;
@group(0) @binding(4) var<uniform> d: MatmulDims;

// Split s of k writes its partial product at c_off + s m n (matmul_dims.wgsl; dx: s = 0).
fn put(m: u32, q: u32, v: vec4<f32>, s: u32) {
    let n4 = d.n / 4u;
    if m >= d.m || q >= n4 {
        return;
    }
    let o = d.c_off / 4u + (s * d.m + m) * n4 + q;
    var r = v;
    if d.add != 0u {
        r += dadd[m * n4 + q];
    }
    if d.accumulate != 0u {
        r += c[o];
    }
    c[o] = r;
}
";

fn header(what: &str, blk: &Blocking) -> String {
    format!(
        "// Generated by src/nn/ops/linear_blocked.rs ({what}, blocking {}, {} invocations): see that\n\
         // file for the mapping. CPU reference: nn::ref_cpu::{{linear_forward, linear_backward}}.\n",
        blk.label(),
        blk.wg
    )
}

/// Forward with optional tangent (entry `forward`, the bindings of linear4.wgsl):
/// z = x W + b, y = act(z) (+ x), ty = act'(z) (tx W) (+ tx), for `spec`'s activation, tangent
/// and residual (the uniform's act, tangent and residual are not read).
pub fn forward(blk: &Blocking, spec: ForwardSpec) -> String {
    blk.check();
    let (rows, quads) = (blk.rows, blk.quads);
    let loads = RowLoads { subgroup: blk.subgroup, rows };
    let mut s = header("linear forward", blk);
    s += &spec.constants();
    s += include_str!("../../../shaders/nn/act.wgsl");
    s += include_str!("../../../shaders/nn/linear_dims.wgsl");
    s += include_str!("../../../shaders/nn/linear4_io.wgsl");
    s += "\n";
    s += LINEAR_STORE;
    s += "\n";
    s += &blk.entry("forward");
    s += "    let o4 = d.out / 4u;\n    let i4 = d.inp / 4u;\n    let last = d.rows - 1u;\n";
    s += &blk.origin();
    for c in 0..quads {
        let _ = writeln!(s, "    let q{c} = min(qb + {c}u, o4 - 1u);");
        let _ = writeln!(s, "    let bias{c} = params[d.b_off / 4u + q{c}];");
    }
    s += &loads.bases("x", "i4");
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    var a{r}_{c} = bias{c};");
            let _ = writeln!(s, "    var t{r}_{c} = vec4(0.0);");
        }
    }
    s += "    let wb = d.w_off / 4u;\n";
    {
        let tangent = spec.tangent;
        s += "    for (var kq = 0u; kq < i4; kq++) {\n";
        s += "        let w = wb + 4u * kq * o4;\n";
        for c in 0..quads {
            for j in 0..4 {
                let _ = writeln!(s, "        let w{c}_{j} = params[w + {j}u * o4 + q{c}];");
            }
        }
        s += &loads.loads("x", "x", "x", "kq");
        if tangent {
            s += &loads.loads("t", "x", "tx", "kq");
        }
        for r in 0..rows {
            let _ = writeln!(s, "        let xv{r} = {};", loads.value("x", r));
            if tangent {
                let _ = writeln!(s, "        let tv{r} = {};", loads.value("t", r));
            }
            for c in 0..quads {
                let _ = writeln!(s, "        a{r}_{c} = mac(a{r}_{c}, xv{r}, w{c}_0, w{c}_1, w{c}_2, w{c}_3);");
                if tangent {
                    let _ = writeln!(s, "        t{r}_{c} = mac(t{r}_{c}, tv{r}, w{c}_0, w{c}_1, w{c}_2, w{c}_3);");
                }
            }
        }
        s += "    }\n";
    }
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    store(m0 + {r}u, qb + {c}u, a{r}_{c}, t{r}_{c});");
        }
    }
    s += "}\n";
    s
}

/// dx (+)= dz W^T (+ dy) (entry `dx`, the bindings and MatmulDims of matmul4.wgsl `dx`):
/// C[m, n] = sum_k a[m, k] b[n, k], a = dz [m = B, k = O], b = W [n = I, k = O] at b_off.
pub fn dx(blk: &Blocking) -> String {
    blk.check();
    let (rows, quads) = (blk.rows, blk.quads);
    let loads = RowLoads { subgroup: blk.subgroup, rows };
    let mut s = header("linear dx", blk);
    s += include_str!("../../../shaders/nn/matmul_dims.wgsl");
    s += MATMUL_BINDINGS;
    s += "
fn dots(av: vec4<f32>, w0: vec4<f32>, w1: vec4<f32>, w2: vec4<f32>, w3: vec4<f32>) -> vec4<f32> {
    return vec4(dot(av, w0), dot(av, w1), dot(av, w2), dot(av, w3));
}

";
    s += &blk.entry("dx");
    s += "    let n4 = d.n / 4u;\n    let k4 = d.k / 4u;\n    let last = d.m - 1u;\n";
    s += &blk.origin();
    // The lane's weight rows: W[i, :] for its 4 quads x 4 columns i.
    for c in 0..quads {
        let _ = writeln!(s, "    let q{c} = min(qb + {c}u, n4 - 1u);");
        for j in 0..4 {
            let _ = writeln!(s, "    let r{c}_{j} = d.b_off / 4u + (4u * q{c} + {j}u) * k4;");
        }
    }
    s += &loads.bases("a", "k4");
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    var c{r}_{c} = vec4(0.0);");
        }
    }
    s += "    for (var kq = 0u; kq < k4; kq++) {\n";
    for c in 0..quads {
        for j in 0..4 {
            let _ = writeln!(s, "        let w{c}_{j} = b[r{c}_{j} + kq];");
        }
    }
    s += &loads.loads("a", "a", "a", "kq");
    for r in 0..rows {
        let _ = writeln!(s, "        let av{r} = {};", loads.value("a", r));
        for c in 0..quads {
            let _ = writeln!(s, "        c{r}_{c} += dots(av{r}, w{c}_0, w{c}_1, w{c}_2, w{c}_3);");
        }
    }
    s += "    }\n";
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    put(m0 + {r}u, qb + {c}u, c{r}_{c}, 0u);");
        }
    }
    s += "}\n";
    s
}

/// dW (+)= x^T dz (entry `dw`, the bindings and MatmulDims of matmul4.wgsl `dw`):
/// C[m, n] = sum_k a[k, m] b[k, n], a = x [k = B, m = I], b = dz [k = B, n = O]. Rows here are
/// weight rows (inputs i); the sum runs over the batch, two rows of it per step. With subgroups
/// lane l loads x[k + l / 4, 16 j + 4 (l % 4) ..] for each 16-row slice j and row i is
/// component i % 4 of lane (i % 16) / 4 (+ 4 for the second batch row). Workgroup z sums only
/// its split of the batch (matmul_dims.wgsl), so a tall batch into a small weight still fills
/// the device.
pub fn dw(blk: &Blocking) -> String {
    blk.check();
    let (rows, quads) = (blk.rows, blk.quads);
    assert!(
        rows % 4 == 0 && (rows % 16 == 0 || !blk.subgroup),
        "dw rows come in quads (16-row slices with subgroups): {blk:?}"
    );
    let mut s = header("linear dW", blk);
    s += include_str!("../../../shaders/nn/matmul_dims.wgsl");
    s += MATMUL_BINDINGS;
    s += "\n";
    s += &blk.entry("dw");
    s += "    let n4 = d.n / 4u;\n    let m4 = d.m / 4u;\n    let lastk = d.k - 1u;\n";
    s += &blk.origin();
    for c in 0..quads {
        let _ = writeln!(s, "    let q{c} = min(qb + {c}u, n4 - 1u);");
    }
    if blk.subgroup {
        for j in 0..rows / 16 {
            let _ = writeln!(s, "    let iq{j} = min(m0 / 4u + {}u + l % 4u, m4 - 1u);", 4 * j);
        }
    } else {
        for j in 0..rows.div_ceil(4) {
            let _ = writeln!(s, "    let iq{j} = min(m0 / 4u + {j}u, m4 - 1u);");
        }
    }
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    var c{r}_{c} = vec4(0.0);");
        }
    }
    s += "    let kb = wid.z * d.k_split;\n    let ke = min(kb + d.k_split, d.k);\n";
    s += "    for (var k = kb; k < ke; k += 2u) {\n";
    // Batch rows past the split's end read a clamped row with a zero input, so they add nothing.
    for h in 0..2 {
        let _ = writeln!(s, "        let k{h} = min(k + {h}u, lastk);");
        for c in 0..quads {
            let _ = writeln!(s, "        let v{h}_{c} = b[k{h} * n4 + q{c}];");
        }
    }
    if blk.subgroup {
        s += "        let kl = k + l / 4u;\n        let live = kl < ke;\n        let kr = min(kl, lastk) * m4;\n";
        for j in 0..rows / 16 {
            let _ = writeln!(s, "        let xl{j} = select(vec4(0.0), a[kr + iq{j}], live);");
        }
        for h in 0..2 {
            for r in 0..rows {
                let (j, lane, comp) = (r / 16, 4 * h + (r % 16) / 4, ["x", "y", "z", "w"][r % 4]);
                if r % 4 == 0 {
                    let _ = writeln!(s, "        let xb{h}_{} = subgroupBroadcast(xl{j}, {lane}u);", r / 4);
                }
                for c in 0..quads {
                    let _ = writeln!(s, "        c{r}_{c} = fma(vec4(xb{h}_{}.{comp}), v{h}_{c}, c{r}_{c});", r / 4);
                }
            }
        }
    } else {
        s += "        let live1 = k + 1u < ke;\n";
        for h in 0..2 {
            for j in 0..rows.div_ceil(4) {
                if h == 0 {
                    let _ = writeln!(s, "        let xb{h}_{j} = a[k{h} * m4 + iq{j}];");
                } else {
                    let _ = writeln!(s, "        let xb{h}_{j} = select(vec4(0.0), a[k{h} * m4 + iq{j}], live1);");
                }
            }
            for r in 0..rows {
                let comp = ["x", "y", "z", "w"][r % 4];
                for c in 0..quads {
                    let _ = writeln!(s, "        c{r}_{c} = fma(vec4(xb{h}_{}.{comp}), v{h}_{c}, c{r}_{c});", r / 4);
                }
            }
        }
    }
    s += "    }\n";
    for r in 0..rows {
        for c in 0..quads {
            let _ = writeln!(s, "    put(m0 + {r}u, qb + {c}u, c{r}_{c}, wid.z);");
        }
    }
    s += "}\n";
    s
}
