//! The statistics of the study's tables: mean and sample standard deviation over training
//! seeds, and paired differences with their 95 % t intervals.

/// Mean and sample standard deviation.
pub fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n.max(1.0);
    let sd = if x.len() > 1 { (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

/// The 0.975 quantile of Student's t with `dof` degrees of freedom (two-sided 95 %), from the
/// standard table (1..=30; the normal's 1.96 beyond).
pub fn t975(dof: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    if dof == 0 { f64::NAN } else { T.get(dof - 1).copied().unwrap_or(1.96) }
}

/// Mean of paired differences and the half-width of its 95 % t interval (NaN for one pair).
pub fn paired(d: &[f64]) -> (f64, f64) {
    let (m, sd) = mean_sd(d);
    let half = if d.len() > 1 { t975(d.len() - 1) * sd / (d.len() as f64).sqrt() } else { f64::NAN };
    (m, half)
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_intervals_by_hand() {
        // d = 1, 2, 3: mean 2, sd 1, t(2) = 4.303: half-width 4.303 / sqrt(3) = 2.4843.
        let (m, h) = paired(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((h - 4.303 / 3f64.sqrt()).abs() < 1e-12);
        assert!(paired(&[1.0]).1.is_nan());
        assert_eq!(t975(1), 12.706);
        assert_eq!(t975(40), 1.96);
    }
}
