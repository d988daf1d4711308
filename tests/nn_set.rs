//! The set encoder on the GPU against the CPU composition phi -> masked pool -> rho, and the
//! adjoint identity <u, J v> = <J^T u, v> of the whole encoder (mean and max pooling).

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::nn::ref_cpu::{self, dot, to_f64};
use feasibleflow::nn::{Activation, Nn, ParamLayout, ParamStore, Program, SetEncoder};
use feasibleflow::util::Rng;

/// f32 GPU against f64 CPU through two MLPs and a pooling.
const GPU_TOL: f64 = 2e-4;
/// Adjoint identity in f32: two long reductions computed differently.
const ADJ_TOL_F32: f64 = 1e-4;

#[test]
fn gpu_set_encoder_matches_cpu_and_satisfies_adjoint_identity() {
    let nn = Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"));
    let ctx = &nn.ctx;
    let mut rng = Rng::new(41);
    let (sets, n, din) = (13, 6, 5);
    for max_pool in [false, true] {
        let mut layout = ParamLayout::new();
        let enc =
            SetEncoder::new(&mut layout, "enc", &[din, 24, 20], &[20, 17, 3], Activation::Gelu, max_pool, &mut rng);
        let store = ParamStore::upload(ctx, &layout).unwrap();
        let p = to_f64(&layout.values);
        let t = enc.tape(&nn, sets, n);
        let x: Vec<f64> = (0..sets * n * din).map(|_| rng.normal()).collect();
        let v: Vec<f64> = (0..sets * n * din).map(|_| rng.normal()).collect();
        let u: Vec<f64> = (0..sets * 3).map(|_| rng.normal()).collect();
        let mut mask: Vec<f64> = (0..sets * n).map(|_| rng.chance(0.7) as u8 as f64).collect();
        mask[n..2 * n].fill(0.0);
        let f = |d: &[f64]| d.iter().map(|&a| a as f32).collect::<Vec<_>>();
        t.phi.x.write(ctx, &f(&x)).unwrap();
        t.phi.tx.write(ctx, &f(&v)).unwrap();
        t.mask.write(ctx, &f(&mask)).unwrap();
        t.rho.doutput().write(ctx, &f(&u)).unwrap();
        let mut prog = Program::new();
        enc.record_forward(&nn, &mut prog, &t, &store.params, true).unwrap();
        prog.submit(ctx);
        let mut bwd = Program::new();
        enc.record_backward(&nn, &mut bwd, &t, &store.params, &store.grads, true).unwrap();
        bwd.submit(ctx);
        let ty = to_f64(&t.rho.toutput().read(ctx).unwrap());
        let y = to_f64(&t.rho.output().read(ctx).unwrap());
        let jtu = to_f64(&t.phi.dx.read(ctx).unwrap());
        // CPU composition.
        let a = ref_cpu::mlp_forward(&enc.phi, &p, &x, Some(&v), sets * n);
        let (pooled, tpooled, _) = ref_cpu::pool_forward(&a.y, Some(&a.ty), &mask, n, 20, max_pool);
        let b = ref_cpu::mlp_forward(&enc.rho, &p, &pooled, Some(&tpooled), sets);
        let scale = b.y.iter().chain(&b.ty).fold(1.0f64, |m, v| m.max(v.abs()));
        for (what, got, want) in [("y", &y, &b.y), ("ty", &ty, &b.ty)] {
            for (i, (g, w)) in got.iter().zip(want.iter()).enumerate() {
                assert!((g - w).abs() / scale <= GPU_TOL, "max={max_pool} {what}[{i}]: {g} vs {w}");
            }
        }
        let (lhs, rhs) = (dot(&u, &ty), dot(&jtu, &v));
        assert!((lhs - rhs).abs() <= ADJ_TOL_F32 * lhs.abs().max(rhs.abs()).max(1.0), "max={max_pool}: {lhs} vs {rhs}");
    }
}
