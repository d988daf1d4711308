//! The multimodal action source: a K-component Gaussian mixture over normalized actions, from
//! k-means (k-means++ seeding with a fixed seed, Lloyd iterations to a fixed point) with a
//! diagonal spread per component. Training draws A_1 from the component nearest the expert;
//! inference draws one source per component (or takes the means).

use super::error::ModelError;
use crate::util::Rng;

/// Smallest per-coordinate spread of a component (normalized units): a component of identical
/// trajectories still explores.
pub const SPREAD_FLOOR: f64 = 0.05;
/// Lloyd iterations at most (assignments usually settle in a few dozen).
pub const MAX_ITERS: usize = 200;

#[derive(Clone, Debug, PartialEq)]
pub struct Gmm {
    pub k: usize,
    pub dim: usize,
    /// [k, dim]
    pub means: Vec<f64>,
    /// [k, dim]
    pub spread: Vec<f64>,
    /// Share of the training actions in each component.
    pub weights: Vec<f64>,
}

fn d2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

impl Gmm {
    /// Fits `k` components to `data` (rows of `dim`); needs at least `k` rows.
    pub fn fit(data: &[Vec<f64>], k: usize, seed: u64) -> Result<Self, ModelError> {
        if k == 0 || data.len() < k {
            return Err(ModelError::TooFewTrajectories { need: k, got: data.len() });
        }
        let dim = data[0].len();
        if data.iter().any(|r| r.len() != dim || r.iter().any(|v| !v.is_finite())) {
            return Err(ModelError::BadActions);
        }
        let mut rng = Rng::new(seed);
        // k-means++: each next centre drawn with probability proportional to d^2.
        let mut centres: Vec<Vec<f64>> = vec![data[rng.below(data.len())].clone()];
        let mut best: Vec<f64> = data.iter().map(|r| d2(r, &centres[0])).collect();
        while centres.len() < k {
            let total: f64 = best.iter().sum();
            let pick = if total > 0.0 {
                let mut u = rng.f64() * total;
                best.iter()
                    .position(|&w| {
                        u -= w;
                        u < 0.0
                    })
                    .unwrap_or(data.len() - 1)
            } else {
                rng.below(data.len())
            };
            centres.push(data[pick].clone());
            for (b, r) in best.iter_mut().zip(data) {
                *b = b.min(d2(r, &centres[centres.len() - 1]));
            }
        }
        let mut assign = vec![usize::MAX; data.len()];
        for _ in 0..MAX_ITERS {
            let mut changed = false;
            for (a, r) in assign.iter_mut().zip(data) {
                let n = nearest_of(&centres, r);
                changed |= *a != n;
                *a = n;
            }
            // New centres; an emptied component takes the point farthest from its centre.
            for (c, centre) in centres.iter_mut().enumerate() {
                let members: Vec<&Vec<f64>> =
                    data.iter().zip(&assign).filter(|(_, a)| **a == c).map(|(r, _)| r).collect();
                if members.is_empty() {
                    continue;
                }
                for (j, v) in centre.iter_mut().enumerate() {
                    *v = members.iter().map(|r| r[j]).sum::<f64>() / members.len() as f64;
                }
            }
            for c in 0..k {
                if !assign.contains(&c) {
                    let far = (0..data.len())
                        .max_by(|&i, &j| {
                            d2(&data[i], &centres[assign[i]]).total_cmp(&d2(&data[j], &centres[assign[j]]))
                        })
                        .expect("data is not empty");
                    centres[c] = data[far].clone();
                    assign[far] = c;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let mut spread = vec![0.0; k * dim];
        let mut weights = vec![0.0; k];
        for c in 0..k {
            let members: Vec<&Vec<f64>> = data.iter().zip(&assign).filter(|(_, a)| **a == c).map(|(r, _)| r).collect();
            weights[c] = members.len() as f64 / data.len() as f64;
            for j in 0..dim {
                let var =
                    members.iter().map(|r| (r[j] - centres[c][j]).powi(2)).sum::<f64>() / members.len().max(1) as f64;
                spread[c * dim + j] = var.sqrt().max(SPREAD_FLOOR);
            }
        }
        Ok(Self { k, dim, means: centres.concat(), spread, weights })
    }

    pub fn mean(&self, c: usize) -> &[f64] {
        &self.means[c * self.dim..(c + 1) * self.dim]
    }

    pub fn spread_of(&self, c: usize) -> &[f64] {
        &self.spread[c * self.dim..(c + 1) * self.dim]
    }

    /// The component whose mean is nearest to `a` (Euclidean, normalized space).
    pub fn nearest(&self, a: &[f64]) -> usize {
        (0..self.k).min_by(|&i, &j| d2(a, self.mean(i)).total_cmp(&d2(a, self.mean(j)))).expect("k >= 1")
    }

    /// A draw from component `c`.
    pub fn sample(&self, c: usize, rng: &mut Rng) -> Vec<f64> {
        self.mean(c).iter().zip(self.spread_of(c)).map(|(m, s)| m + s * rng.normal()).collect()
    }

    /// As checkpoint tensors: means [k, dim], spread [k, dim], weights [k].
    pub fn to_flat(&self) -> [Vec<f32>; 3] {
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect();
        [f(&self.means), f(&self.spread), f(&self.weights)]
    }

    pub fn from_flat(k: usize, dim: usize, means: &[f32], spread: &[f32], weights: &[f32]) -> Option<Self> {
        let ok = means.len() == k * dim
            && spread.len() == k * dim
            && weights.len() == k
            && means.iter().chain(spread).chain(weights).all(|v| v.is_finite())
            && spread.iter().all(|&s| s > 0.0);
        let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect();
        ok.then(|| Self { k, dim, means: f(means), spread: f(spread), weights: f(weights) })
    }
}

fn nearest_of(centres: &[Vec<f64>], r: &[f64]) -> usize {
    (0..centres.len()).min_by(|&i, &j| d2(r, &centres[i]).total_cmp(&d2(r, &centres[j]))).expect("centres")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blobs(seed: u64) -> Vec<Vec<f64>> {
        let mut rng = Rng::new(seed);
        let centres = [[-5.0, 0.0], [5.0, 0.0], [0.0, 6.0]];
        (0..300).map(|i| centres[i % 3].iter().map(|c| c + 0.3 * rng.normal()).collect()).collect()
    }

    #[test]
    fn kmeans_finds_separated_blobs_deterministically() {
        let data = blobs(1);
        let g = Gmm::fit(&data, 3, 7).unwrap();
        assert_eq!(g, Gmm::fit(&data, 3, 7).unwrap(), "fixed seed, same mixture");
        let mut found: Vec<(i64, i64)> =
            (0..3).map(|c| (g.mean(c)[0].round() as i64, g.mean(c)[1].round() as i64)).collect();
        found.sort();
        assert_eq!(found, vec![(-5, 0), (0, 6), (5, 0)]);
        for c in 0..3 {
            assert!((g.weights[c] - 1.0 / 3.0).abs() < 1e-9);
            assert!(g.spread_of(c).iter().all(|&s| (0.2..0.4).contains(&s)), "{:?}", g.spread_of(c));
        }
        assert_eq!(g.nearest(&[4.0, 1.0]), (0..3).find(|&c| g.mean(c)[0] > 4.0).unwrap());
        let back = Gmm::from_flat(3, 2, &g.to_flat()[0], &g.to_flat()[1], &g.to_flat()[2]).unwrap();
        assert_eq!(back.nearest(&[0.0, 5.0]), g.nearest(&[0.0, 5.0]));
    }

    #[test]
    fn degenerate_inputs() {
        assert!(Gmm::fit(&blobs(2)[..2], 3, 0).is_err());
        // Identical points: every component is that point, spread at the floor.
        let same = vec![vec![1.0, 2.0]; 10];
        let g = Gmm::fit(&same, 4, 0).unwrap();
        assert!(g.spread.iter().all(|&s| s == SPREAD_FLOOR));
        assert!((g.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
