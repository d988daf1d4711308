//! Residual add, concatenation and split along features: CPU reference against central
//! differences in f64 (tangent and backward) and the adjoint identity <u, J v> = <J^T u, v>; the
//! GPU against the CPU reference on sizes that are not multiples of the 256-wide workgroup
//! (B = 37, F1 = 19, F2 = 5), with accumulating backwards; the GPU adjoint identity; and a
//! residual block composed from a plain linear layer and the add op against the fused residual
//! layer.

mod nn_common;

use nn_common::*;

use feasibleflow::nn::ops::join::{
    record_add_backward, record_add_forward, record_columns, record_concat_backward, record_concat_forward,
    record_split_backward, record_split_forward,
};
use feasibleflow::nn::ops::linear::{BackwardIn, ForwardOut, record_linear_backward, record_linear_forward};
use feasibleflow::nn::ref_cpu::{self, dot, to_f64};
use feasibleflow::nn::{Activation, LinearLayer, ParamLayout, ParamStore, Program, Tensor};
use feasibleflow::util::Rng;

/// Copies are exact in f32; one f32 add of inputs rounded from f64 is off by ~1e-7 relative.
const GPU_TOL: f64 = 1e-6;
/// Adjoint identity in f64: only rounding separates the two sides.
const ADJ_TOL_F64: f64 = 1e-12;
/// Adjoint identity in f32 on the GPU: dot products of ~900 terms summed in f64 from f32 values.
const ADJ_TOL_F32: f64 = 1e-5;
/// A fused f32 linear layer (19 products per output) against its f64 reference.
const LINEAR_TOL: f64 = 2e-4;
/// Fused and composed residual blocks differ only in where x is added (one f32 add).
const COMPOSE_TOL: f64 = 1e-6;

const B: usize = 37;
const F1: usize = 19;
const F2: usize = 5;

/// f64 values rounded to f32 and back, so the CPU reference sees exactly the GPU's inputs.
fn round32(v: Vec<f64>) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

fn cat(a: &[f64], b: &[f64]) -> Vec<f64> {
    [a, b].concat()
}

#[test]
fn cpu_references_match_central_differences_and_adjoint_identity() {
    let mut rng = Rng::new(41);
    let (b, n) = (4, 3 * 7);
    // Residual add as a map of the stacked inputs x = (a, b).
    let add = |x: &[f64]| ref_cpu::add(&x[..n], &x[n..]);
    let (x, v, u) = (randn(&mut rng, 2 * n), randn(&mut rng, 2 * n), randn(&mut rng, n));
    let t = ref_cpu::add(&v[..n], &v[n..]);
    fd_tangent("add tangent", &x, &v, &t, add);
    let (da, db) = ref_cpu::add_backward(&u);
    let jtu = cat(&da, &db);
    fd_grad("add backward", &x, &jtu, |x| dot(&u, &add(x)));
    let (lhs, rhs) = (dot(&u, &t), dot(&jtu, &v));
    assert!(relative(lhs, rhs) < ADJ_TOL_F64, "add: <u,Jv> {lhs} vs <J^T u,v> {rhs}");

    // Concat [B, 3] and [B, 4] into [B, 7] as a map of the stacked inputs; split is its inverse.
    let (f1, f2) = (3, 4);
    let (na, nb) = (b * f1, b * f2);
    let concat = |x: &[f64]| ref_cpu::concat(&x[..na], &x[na..], f1, f2);
    let (x, v, u) = (randn(&mut rng, na + nb), randn(&mut rng, na + nb), randn(&mut rng, na + nb));
    let t = ref_cpu::concat(&v[..na], &v[na..], f1, f2);
    fd_tangent("concat tangent", &x, &v, &t, concat);
    let (ua, ub) = ref_cpu::split(&u, f1, f2);
    let jtu = cat(&ua, &ub);
    fd_grad("concat backward", &x, &jtu, |x| dot(&u, &concat(x)));
    let (lhs, rhs) = (dot(&u, &t), dot(&jtu, &v));
    assert!(relative(lhs, rhs) < ADJ_TOL_F64, "concat: <u,Jv> {lhs} vs <J^T u,v> {rhs}");
    assert_eq!(ref_cpu::split(&concat(&x), f1, f2), (x[..na].to_vec(), x[na..].to_vec()), "split inverts concat");

    // Split [B, 7] into the stacked outputs (a, b).
    let split = |x: &[f64]| {
        let (a, b) = ref_cpu::split(x, f1, f2);
        cat(&a, &b)
    };
    let (x, v, u) = (randn(&mut rng, na + nb), randn(&mut rng, na + nb), randn(&mut rng, na + nb));
    let t = split(&v);
    fd_tangent("split tangent", &x, &v, &t, split);
    let jtu = ref_cpu::concat(&u[..na], &u[na..], f1, f2);
    fd_grad("split backward", &x, &jtu, |x| dot(&u, &split(x)));
    let (lhs, rhs) = (dot(&u, &t), dot(&jtu, &v));
    assert!(relative(lhs, rhs) < ADJ_TOL_F64, "split: <u,Jv> {lhs} vs <J^T u,v> {rhs}");

    // The column primitive agrees with concat when it writes both blocks.
    let (a, bb) = (randn(&mut rng, na), randn(&mut rng, nb));
    let mut y = vec![f64::NAN; na + nb];
    ref_cpu::columns(&mut y, f1 + f2, 0, &a, f1, 0, f1, false);
    ref_cpu::columns(&mut y, f1 + f2, f1, &bb, f2, 0, f2, false);
    assert_eq!(y, ref_cpu::concat(&a, &bb, f1, f2));
}

#[test]
fn gpu_add_concat_split_match_cpu_with_accumulating_backwards() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(42);
    let t = |name, c, v: &[f64]| Tensor::from_host(ctx, name, B, c, &f32v(v)).unwrap();
    let z = |name, c| Tensor::zeros(ctx, name, B, c);
    let r = |rng: &mut Rng, n| round32(randn(rng, n));

    // Residual add over [B, F1]; gradients start non-zero to show they accumulate.
    let (a, b, ta, tb, dy) =
        (r(&mut rng, B * F1), r(&mut rng, B * F1), r(&mut rng, B * F1), r(&mut rng, B * F1), r(&mut rng, B * F1));
    let (da0, db0) = (r(&mut rng, B * F1), r(&mut rng, B * F1));
    let (ga, gb, gta, gtb, gdy) =
        (t("a", F1, &a), t("b", F1, &b), t("ta", F1, &ta), t("tb", F1, &tb), t("dy", F1, &dy));
    let (gda, gdb) = (t("da", F1, &da0), t("db", F1, &db0));
    let (y, ty) = (z("y", F1), z("ty", F1));
    let mut prog = Program::new();
    record_add_forward(&nn, &mut prog, &y, &ty, &ga, &gb, Some((&gta, &gtb))).unwrap();
    record_add_backward(&nn, &mut prog, Some(&gda), Some(&gdb), &gdy).unwrap();
    prog.submit(ctx);
    let (rda, rdb) = ref_cpu::add_backward(&dy);
    close("add y", &read(&nn, &y), &ref_cpu::add(&a, &b), GPU_TOL);
    close("add ty", &read(&nn, &ty), &ref_cpu::add(&ta, &tb), GPU_TOL);
    close("add da", &read(&nn, &gda), &ref_cpu::add(&da0, &rda), GPU_TOL);
    close("add db", &read(&nn, &gdb), &ref_cpu::add(&db0, &rdb), GPU_TOL);
    // y = x + x: one gradient tensor receives both contributions.
    let gdx = t("dx", F1, &da0);
    let mut prog = Program::new();
    record_add_backward(&nn, &mut prog, Some(&gdx), Some(&gdx), &gdy).unwrap();
    prog.submit(ctx);
    close("add x + x dx", &read(&nn, &gdx), &ref_cpu::add(&ref_cpu::add(&da0, &dy), &dy), GPU_TOL);

    // Concat [B, F1] | [B, F2] -> [B, F1 + F2] and split back, with tangents.
    let w = F1 + F2;
    let (a, b, ta, tb) = (r(&mut rng, B * F1), r(&mut rng, B * F2), r(&mut rng, B * F1), r(&mut rng, B * F2));
    let (ga, gb, gta, gtb) = (t("a", F1, &a), t("b", F2, &b), t("ta", F1, &ta), t("tb", F2, &tb));
    let (y, ty) = (z("y", w), z("ty", w));
    let (sa, sb, sta, stb) = (z("sa", F1), z("sb", F2), z("sta", F1), z("stb", F2));
    let mut prog = Program::new();
    record_concat_forward(&nn, &mut prog, &y, &ty, &ga, &gb, Some((&gta, &gtb))).unwrap();
    record_split_forward(&nn, &mut prog, &sa, &sb, &sta, &stb, &y, Some(&ty)).unwrap();
    prog.submit(ctx);
    close("concat y", &read(&nn, &y), &ref_cpu::concat(&a, &b, F1, F2), GPU_TOL);
    close("concat ty", &read(&nn, &ty), &ref_cpu::concat(&ta, &tb, F1, F2), GPU_TOL);
    // Split of an independent wide input against the reference.
    let (x, tx) = (r(&mut rng, B * w), r(&mut rng, B * w));
    let (gx, gtx) = (t("x", w, &x), t("tx", w, &tx));
    let mut prog = Program::new();
    record_split_forward(&nn, &mut prog, &sa, &sb, &sta, &stb, &gx, Some(&gtx)).unwrap();
    prog.submit(ctx);
    let ((ra, rb), (rta, rtb)) = (ref_cpu::split(&x, F1, F2), ref_cpu::split(&tx, F1, F2));
    close("split a", &read(&nn, &sa), &ra, GPU_TOL);
    close("split b", &read(&nn, &sb), &rb, GPU_TOL);
    close("split ta", &read(&nn, &sta), &rta, GPU_TOL);
    close("split tb", &read(&nn, &stb), &rtb, GPU_TOL);

    // Backwards: concat's splits dy into da, db; split's concatenates da, db into dx (all +=).
    let (dy, da0, db0, dx0) = (r(&mut rng, B * w), r(&mut rng, B * F1), r(&mut rng, B * F2), r(&mut rng, B * w));
    let (gdy, gda, gdb, gdx) = (t("dy", w, &dy), t("da", F1, &da0), t("db", F2, &db0), t("dx", w, &dx0));
    let (ua, ub) = (r(&mut rng, B * F1), r(&mut rng, B * F2));
    let (gua, gub) = (t("ua", F1, &ua), t("ub", F2, &ub));
    let mut prog = Program::new();
    record_concat_backward(&nn, &mut prog, Some(&gda), Some(&gdb), &gdy, F1).unwrap();
    record_split_backward(&nn, &mut prog, &gdx, &gua, &gub).unwrap();
    prog.submit(ctx);
    let (rda, rdb) = ref_cpu::split(&dy, F1, F2);
    close("concat da", &read(&nn, &gda), &ref_cpu::add(&da0, &rda), GPU_TOL);
    close("concat db", &read(&nn, &gdb), &ref_cpu::add(&db0, &rdb), GPU_TOL);
    close("split dx", &read(&nn, &gdx), &ref_cpu::add(&dx0, &ref_cpu::concat(&ua, &ub, F1, F2)), GPU_TOL);

    // The column primitive at an interior offset, accumulating, against its reference.
    let (src, dst0) = (r(&mut rng, B * w), r(&mut rng, B * 11));
    let gdst = t("dst", 11, &dst0);
    let mut prog = Program::new();
    record_columns(&nn, &mut prog, &gdst, 4, &t("src", w, &src), 13, 7, true).unwrap();
    prog.submit(ctx);
    let mut want = dst0.clone();
    ref_cpu::columns(&mut want, 11, 4, &src, w, 13, 7, true);
    close("columns", &read(&nn, &gdst), &want, GPU_TOL);
}

#[test]
fn gpu_tangents_and_backwards_satisfy_adjoint_identity() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(43);
    let t = |name, c, v: &[f64]| Tensor::from_host(ctx, name, B, c, &f32v(v)).unwrap();
    let z = |name, c| Tensor::zeros(ctx, name, B, c);
    let w = F1 + F2;
    let (x1, x2, v1, v2, u) = (
        randn(&mut rng, B * F1),
        randn(&mut rng, B * F2),
        randn(&mut rng, B * F1),
        randn(&mut rng, B * F2),
        randn(&mut rng, B * w),
    );
    let (gx1, gx2, gv1, gv2, gu) =
        (t("x1", F1, &x1), t("x2", F2, &x2), t("v1", F1, &v1), t("v2", F2, &v2), t("u", w, &u));
    // Concat: <u, [v1 | v2]> = <split(u), (v1, v2)>.
    let (y, ty, d1, d2) = (z("y", w), z("ty", w), z("d1", F1), z("d2", F2));
    let mut prog = Program::new();
    record_concat_forward(&nn, &mut prog, &y, &ty, &gx1, &gx2, Some((&gv1, &gv2))).unwrap();
    record_concat_backward(&nn, &mut prog, Some(&d1), Some(&d2), &gu, F1).unwrap();
    prog.submit(ctx);
    let (lhs, rhs) = (dot(&u, &read(&nn, &ty)), dot(&read(&nn, &d1), &v1) + dot(&read(&nn, &d2), &v2));
    assert!(relative(lhs, rhs) < ADJ_TOL_F32, "GPU concat: <u,Jv> {lhs} vs <J^T u,v> {rhs}");
    // Split: <(u1, u2), split(v)> = <[u1 | u2], v>, with v = ty and u = (x1, x2) reused.
    let (s1, s2, ts1, ts2, dx) = (z("s1", F1), z("s2", F2), z("ts1", F1), z("ts2", F2), z("dx", w));
    let mut prog = Program::new();
    record_split_forward(&nn, &mut prog, &s1, &s2, &ts1, &ts2, &y, Some(&gu)).unwrap();
    record_split_backward(&nn, &mut prog, &dx, &gx1, &gx2).unwrap();
    prog.submit(ctx);
    let (lhs, rhs) = (dot(&x1, &read(&nn, &ts1)) + dot(&x2, &read(&nn, &ts2)), dot(&read(&nn, &dx), &u));
    assert!(relative(lhs, rhs) < ADJ_TOL_F32, "GPU split: <u,Jv> {lhs} vs <J^T u,v> {rhs}");
    // Add over [B, F1 + F2]: <u, va + vb> = <u, va> + <u, vb>.
    let (a, b, va, vb) =
        (randn(&mut rng, B * w), randn(&mut rng, B * w), randn(&mut rng, B * w), randn(&mut rng, B * w));
    let (y, ty, da, db) = (z("y", w), z("ty", w), z("da", w), z("db", w));
    let mut prog = Program::new();
    record_add_forward(
        &nn,
        &mut prog,
        &y,
        &ty,
        &t("a", w, &a),
        &t("b", w, &b),
        Some((&t("va", w, &va), &t("vb", w, &vb))),
    )
    .unwrap();
    record_add_backward(&nn, &mut prog, Some(&da), Some(&db), &gu).unwrap();
    prog.submit(ctx);
    let (lhs, rhs) = (dot(&u, &read(&nn, &ty)), dot(&read(&nn, &da), &va) + dot(&read(&nn, &db), &vb));
    assert!(relative(lhs, rhs) < ADJ_TOL_F32, "GPU add: <u,Jv> {lhs} vs <J^T u,v> {rhs}");
}

/// The fused residual layer y = x + act(x W + b) against the same layer without its residual
/// plus the add op: forward, tangent, input gradient and parameter gradients.
#[test]
fn residual_block_from_add_op_matches_fused_residual_layer() {
    let nn = nn();
    let ctx = &nn.ctx;
    let mut rng = Rng::new(44);
    let mut layout = ParamLayout::new();
    let fused = LinearLayer::new(&mut layout, "r", F1, F1, Activation::Silu, true, 0.5, &mut rng);
    let plain = LinearLayer { residual: false, ..fused.clone() };
    let t = |name, v: &[f64]| Tensor::from_host(ctx, name, B, F1, &f32v(v)).unwrap();
    let z = |name| Tensor::zeros(ctx, name, B, F1);
    let (x, v, u) = (randn(&mut rng, B * F1), randn(&mut rng, B * F1), randn(&mut rng, B * F1));
    let (gx, gv, gu) = (t("x", &x), t("v", &v), t("u", &u));
    let mut outs = Vec::new();
    for composed in [false, true] {
        let store = ParamStore::upload(ctx, &layout).unwrap();
        let (y, zz, ty, dz, dx) = (z("y"), z("z"), z("ty"), z("dz"), z("dx"));
        let (f, tf) = (z("f"), z("tf"));
        let mut prog = Program::new();
        if composed {
            let out = ForwardOut { y: &f, z: &zz, ty: &tf };
            record_linear_forward(&nn, &mut prog, out, &gx, Some(&gv), store.params.gpu(), &plain).unwrap();
            record_add_forward(&nn, &mut prog, &y, &ty, &gx, &f, Some((&gv, &tf))).unwrap();
            // The branch's output gradient is u itself (add passes dy through unchanged).
            let inp = BackwardIn { dy: &gu, x: &gx, z: &zz };
            record_linear_backward(&nn, &mut prog, Some(&dx), store.grads.gpu(), &dz, inp, store.params.gpu(), &plain)
                .unwrap();
            record_add_backward(&nn, &mut prog, Some(&dx), None, &gu).unwrap();
        } else {
            let out = ForwardOut { y: &y, z: &zz, ty: &ty };
            record_linear_forward(&nn, &mut prog, out, &gx, Some(&gv), store.params.gpu(), &fused).unwrap();
            let inp = BackwardIn { dy: &gu, x: &gx, z: &zz };
            record_linear_backward(&nn, &mut prog, Some(&dx), store.grads.gpu(), &dz, inp, store.params.gpu(), &fused)
                .unwrap();
        }
        prog.submit(ctx);
        outs.push([read(&nn, &y), read(&nn, &ty), read(&nn, &dx), read(&nn, store.grads.gpu())]);
    }
    let p = to_f64(&layout.values);
    let (ry, _, rty) = ref_cpu::linear_forward(&fused, &p, &x, Some(&v), B);
    close("fused residual y", &outs[0][0], &ry, LINEAR_TOL);
    close("fused residual ty", &outs[0][1], &rty, LINEAR_TOL);
    for (k, what) in ["y", "ty", "dx", "grads"].iter().enumerate() {
        close(&format!("composed residual {what}"), &outs[1][k], &outs[0][k], COMPOSE_TOL);
    }
}

#[test]
fn wrong_shapes_are_errors_not_panics() {
    let nn = nn();
    let ctx = &nn.ctx;
    let z = |name, r, c| Tensor::zeros(ctx, name, r, c);
    let (a, b, b_rows, wide, wrong) =
        (z("a", B, F1), z("b", B, F2), z("b", B + 1, F2), z("y", B, F1 + F2), z("w", B, F1 + F2 + 1));
    let mut prog = Program::new();
    assert!(record_add_forward(&nn, &mut prog, &a, &a, &a, &b, None).is_err());
    assert!(record_add_backward(&nn, &mut prog, Some(&b), None, &a).is_err());
    assert!(record_concat_forward(&nn, &mut prog, &wrong, &wrong, &a, &b, None).is_err());
    assert!(record_concat_forward(&nn, &mut prog, &wide, &wide, &a, &b_rows, None).is_err());
    assert!(record_concat_forward(&nn, &mut prog, &wide, &a, &a, &b, Some((&a, &b))).is_err());
    assert!(record_concat_backward(&nn, &mut prog, Some(&a), Some(&b), &wide, F1 + F2 + 1).is_err());
    assert!(record_concat_backward(&nn, &mut prog, Some(&b), None, &wide, F1).is_err());
    assert!(record_split_forward(&nn, &mut prog, &a, &b, &a, &b, &wrong, None).is_err());
    assert!(record_split_backward(&nn, &mut prog, &wrong, &a, &b).is_err());
    assert!(record_columns(&nn, &mut prog, &a, F1 - 2, &wide, 0, 3, false).is_err());
    assert!(record_columns(&nn, &mut prog, &b_rows, 0, &wide, 0, 3, false).is_err());
    assert!(prog.is_empty(), "nothing is recorded for a rejected call");
    let err = record_split_backward(&nn, &mut prog, &wrong, &a, &b).unwrap_err().to_string();
    assert!(!err.contains('\n') && err.contains("split"), "one-line error naming the op: {err}");
}
