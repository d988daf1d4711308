//! Activations: codes shared with shaders/nn/act.wgsl, and their f64 CPU reference.

use std::str::FromStr;

/// Pointwise nonlinearity applied to a linear layer's pre-activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Silu,
    /// The tanh form of GELU.
    Gelu,
    Tanh,
}

const GELU_A: f64 = 0.797_884_560_802_865_4; // sqrt(2 / pi)
const GELU_B: f64 = 0.044715;

impl Activation {
    pub const ALL: [Activation; 5] =
        [Activation::Identity, Activation::Relu, Activation::Silu, Activation::Gelu, Activation::Tanh];

    /// The `act` code of the WGSL kernels.
    pub fn code(self) -> u32 {
        match self {
            Activation::Identity => 0,
            Activation::Relu => 1,
            Activation::Silu => 2,
            Activation::Gelu => 3,
            Activation::Tanh => 4,
        }
    }

    pub fn eval(self, z: f64) -> f64 {
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Silu => z / (1.0 + (-z).exp()),
            Activation::Gelu => 0.5 * z * (1.0 + (GELU_A * (z + GELU_B * z * z * z)).tanh()),
            Activation::Tanh => z.tanh(),
        }
    }

    /// d eval / dz (ReLU: 0 at z = 0).
    pub fn deriv(self, z: f64) -> f64 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => {
                if z > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Silu => {
                let s = 1.0 / (1.0 + (-z).exp());
                s * (1.0 + z * (1.0 - s))
            }
            Activation::Gelu => {
                let th = (GELU_A * (z + GELU_B * z * z * z)).tanh();
                let du = GELU_A * (1.0 + 3.0 * GELU_B * z * z);
                0.5 * (1.0 + th) + 0.5 * z * (1.0 - th * th) * du
            }
            Activation::Tanh => 1.0 - z.tanh().powi(2),
        }
    }
}

/// The same in f32, for the native executor (its rule beside the f64 one).
impl Activation {
    #[inline]
    pub fn eval_f32(self, z: f32) -> f32 {
        const A: f32 = GELU_A as f32;
        const B: f32 = GELU_B as f32;
        match self {
            Activation::Identity => z,
            Activation::Relu => z.max(0.0),
            Activation::Silu => z / (1.0 + (-z).exp()),
            Activation::Gelu => 0.5 * z * (1.0 + (A * (z + B * z * z * z)).tanh()),
            Activation::Tanh => z.tanh(),
        }
    }

    /// d eval_f32 / dz (ReLU: 0 at z = 0).
    #[inline]
    pub fn deriv_f32(self, z: f32) -> f32 {
        const A: f32 = GELU_A as f32;
        const B: f32 = GELU_B as f32;
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => (z > 0.0) as u32 as f32,
            Activation::Silu => {
                let s = 1.0 / (1.0 + (-z).exp());
                s * (1.0 + z * (1.0 - s))
            }
            Activation::Gelu => {
                let th = (A * (z + B * z * z * z)).tanh();
                let du = A * (1.0 + 3.0 * B * z * z);
                0.5 * (1.0 + th) + 0.5 * z * (1.0 - th * th) * du
            }
            Activation::Tanh => {
                let t = z.tanh();
                1.0 - t * t
            }
        }
    }
}

impl FromStr for Activation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "identity" | "none" => Ok(Activation::Identity),
            "relu" => Ok(Activation::Relu),
            "silu" | "swish" => Ok(Activation::Silu),
            "gelu" => Ok(Activation::Gelu),
            "tanh" => Ok(Activation::Tanh),
            _ => Err(format!("unknown activation '{s}' (identity, relu, silu, gelu, tanh)")),
        }
    }
}
