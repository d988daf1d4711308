// Activations shared by the linear kernels (prepended to linear.wgsl, linear_backward.wgsl and
// linear4.wgsl by nn::ops::linear). Codes match nn::Activation: 0 identity, 1 ReLU, 2 SiLU,
// 3 GELU (tanh form), 4 tanh. CPU reference: nn::Activation::{eval, deriv} in src/nn/act.rs.

// tanh through exp overflows to inf/inf on some drivers; |x| > 15 is already ±1 in f32.
fn tanh_safe(x: f32) -> f32 {
    return tanh(clamp(x, -15.0, 15.0));
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-clamp(x, -80.0, 80.0)));
}

const GELU_A: f32 = 0.7978845608028654; // sqrt(2 / pi)
const GELU_B: f32 = 0.044715;

fn act_eval(code: u32, z: f32) -> f32 {
    switch code {
        case 1u: { return max(z, 0.0); }
        case 2u: { return z * sigmoid(z); }
        case 3u: { return 0.5 * z * (1.0 + tanh_safe(GELU_A * (z + GELU_B * z * z * z))); }
        case 4u: { return tanh_safe(z); }
        default: { return z; }
    }
}

fn act_deriv(code: u32, z: f32) -> f32 {
    switch code {
        case 1u: { return select(0.0, 1.0, z > 0.0); }
        case 2u: {
            let s = sigmoid(z);
            return s * (1.0 + z * (1.0 - s));
        }
        case 3u: {
            let u = GELU_A * (z + GELU_B * z * z * z);
            let th = tanh_safe(u);
            let du = GELU_A * (1.0 + 3.0 * GELU_B * z * z);
            return 0.5 * (1.0 + th) + 0.5 * z * (1.0 - th * th) * du;
        }
        case 4u: {
            let th = tanh_safe(z);
            return 1.0 - th * th;
        }
        default: { return 1.0; }
    }
}
