//! Test-side re-derivations of NAVSIM's rules, written from NAVSIM's code independently of the
//! evaluator's implementation (dense matrices, direct solves), so acceptance tests can derive
//! their expected values from the rule rather than from the evaluator's output.

/// Solves `a x = b` by Gaussian elimination with partial pivoting (dense, any size).
pub fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for col in 0..n {
        let p = (col..n).max_by(|&x, &z| a[x][col].abs().total_cmp(&a[z][col].abs())).expect("non-empty");
        a.swap(col, p);
        b.swap(col, p);
        for r in col + 1..n {
            let f = a[r][col] / a[col][col];
            for q in col..n {
                a[r][q] -= f * a[col][q];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|q| a[r][q] * x[q]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x
}

/// scipy `savgol_filter(y, window, poly, deriv, delta, mode="interp")` by fitting each output's
/// window directly in raw sample positions (window clipped to the series as NAVSIM does).
pub fn savgol(y: &[f64], window: usize, poly: usize, deriv: usize, delta: f64) -> Vec<f64> {
    let n = y.len();
    let w = window.min(n);
    let half = w / 2;
    (0..n)
        .map(|i| {
            let (start, at) = if i < half {
                (0, i as f64)
            } else if i >= n - half {
                (n - w, (i - (n - w)) as f64)
            } else if w % 2 == 1 {
                (i - half, half as f64)
            } else {
                // scipy's convolution of an even window: samples i - w/2 + 1 ..= i + w/2.
                (i + 1 - half, half as f64 - 0.5)
            };
            let d = poly + 1;
            let a: Vec<Vec<f64>> = (0..d)
                .map(|r| (0..d).map(|q| (0..w).map(|m| (m as f64).powi((r + q) as i32)).sum()).collect())
                .collect();
            let b: Vec<f64> = (0..d).map(|r| (0..w).map(|m| (m as f64).powi(r as i32) * y[start + m]).sum()).collect();
            let coef = solve(a, b);
            let mut v = 0.0;
            for (j, cj) in coef.iter().enumerate().skip(deriv) {
                let falling: f64 = (0..deriv).map(|m| (j - m) as f64).product();
                v += cj * falling * at.powi((j - deriv) as i32);
            }
            v / delta.powi(deriv as i32)
        })
        .collect()
}

/// NAVSIM's speed fit as `batch_lqr_utils.py` builds it: the 2M × M design matrix of the
/// displacements, the banded difference matrix built by its two assignments (the second
/// overwriting the first), and `pinv(AᵀA + λ RᵀR) Aᵀ y`. Returns the M speeds.
pub fn navsim_speed_profile(poses: &[crate::scene::sample::Pose], dt: f64, lambda: f64) -> Vec<f64> {
    let m = poses.len() - 1;
    let mut a = vec![vec![0.0; m]; 2 * m];
    let mut y = vec![0.0; 2 * m];
    for i in 0..m {
        let (s, c) = poses[i].heading.sin_cos();
        y[2 * i] = poses[i + 1].x - poses[i].x;
        y[2 * i + 1] = poses[i + 1].y - poses[i].y;
        for j in 0..=i {
            let w = if j == 0 { dt } else { dt * dt };
            a[2 * i][j] = c * w;
            a[2 * i + 1][j] = s * w;
        }
    }
    // _make_banded_difference_matrix(M - 2): [:, 1:] = I, then [:, :-1] = -I.
    let rows = m - 2;
    let mut banded = vec![vec![0.0; rows + 1]; rows];
    for (i, row) in banded.iter_mut().enumerate() {
        row[i + 1] = 1.0;
    }
    for (i, row) in banded.iter_mut().enumerate() {
        for (q, v) in row.iter_mut().enumerate().take(rows) {
            *v = if q == i { -1.0 } else { 0.0 };
        }
    }
    // R = [0 | banded], acting on (v0, a_0..a_{M-2}).
    let r: Vec<Vec<f64>> = banded.iter().map(|row| std::iter::once(0.0).chain(row.iter().copied()).collect()).collect();
    let mut normal = vec![vec![0.0; m]; m];
    for p in 0..m {
        for q in 0..m {
            normal[p][q] = (0..2 * m).map(|i| a[i][p] * a[i][q]).sum::<f64>()
                + lambda * (0..rows).map(|i| r[i][p] * r[i][q]).sum::<f64>();
        }
    }
    let rhs: Vec<f64> = (0..m).map(|p| (0..2 * m).map(|i| a[i][p] * y[i]).sum()).collect();
    let x = solve(normal, rhs);
    let mut v = x[0];
    let mut out = vec![v];
    for acc in &x[1..] {
        v += acc * dt;
        out.push(v);
    }
    out
}
