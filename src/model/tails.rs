//! The field decoder's output read as feasibility: class probabilities from its logits and
//! their tails P(c >= k), which the outcome ranker, the field's evaluation and the predicted
//! field's images all read.

/// Class probabilities from the decoder's five logits (shifted by their maximum).
pub fn softmax5(z: &[f32]) -> [f32; 5] {
    let m = z.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
    let e: Vec<f32> = z.iter().map(|v| (v - m).exp()).collect();
    let s: f32 = e.iter().sum();
    std::array::from_fn(|i| e[i] / s)
}

/// P(c >= k) for k = 1..=4 from class probabilities (monotone by construction).
pub fn tails(p: &[f32; 5]) -> [f32; 4] {
    let mut t = [0.0; 4];
    let mut acc = 0.0;
    for k in (1..5).rev() {
        acc += p[k];
        t[k - 1] = acc;
    }
    t
}
