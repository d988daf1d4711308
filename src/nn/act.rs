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

/// e^x in f32 without a libm call, so a loop over a row vectorises: x = n ln 2 + r with
/// |r| <= ln 2 / 2 (ln 2 split in two for an exact reduction), e^r by its degree-6 Taylor
/// polynomial (relative error below 2e-7 there), times 2^n built in the exponent bits. Within
/// 2 ulp of `f32::exp` over [-87, 88] (tests/nn_native.rs); clamped outside, so it never gives
/// NaN for a finite input.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E).round();
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// tanh in f32 through [`exp_f32`] (1 - 2 / (e^2x + 1)): absolute error below 1e-7.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    1.0 - 2.0 / (exp_f32(2.0 * x) + 1.0)
}

/// An activation's f32 rule as a type, so a loop over a row is compiled once per activation
/// (inlined, no branch per element: it vectorises). [`with_act32!`] picks the type.
pub trait Act32 {
    fn eval(z: f32) -> f32;
    /// d eval / dz (ReLU: 0 at z = 0).
    fn deriv(z: f32) -> f32;
}

/// The f32 rules of the native executor, beside the f64 ones above, on [`exp_f32`] and
/// [`tanh_f32`].
pub mod act32 {
    use super::{Act32, GELU_A, GELU_B, exp_f32, tanh_f32};

    pub struct Identity;
    pub struct Relu;
    pub struct Silu;
    pub struct Gelu;
    pub struct Tanh;

    impl Act32 for Identity {
        #[inline(always)]
        fn eval(z: f32) -> f32 {
            z
        }
        #[inline(always)]
        fn deriv(_: f32) -> f32 {
            1.0
        }
    }

    impl Act32 for Relu {
        #[inline(always)]
        fn eval(z: f32) -> f32 {
            z.max(0.0)
        }
        #[inline(always)]
        fn deriv(z: f32) -> f32 {
            if z > 0.0 { 1.0 } else { 0.0 }
        }
    }

    impl Act32 for Silu {
        #[inline(always)]
        fn eval(z: f32) -> f32 {
            z / (1.0 + exp_f32(-z))
        }
        #[inline(always)]
        fn deriv(z: f32) -> f32 {
            let s = 1.0 / (1.0 + exp_f32(-z));
            s * (1.0 + z * (1.0 - s))
        }
    }

    const A: f32 = GELU_A as f32;
    const B: f32 = GELU_B as f32;

    impl Act32 for Gelu {
        #[inline(always)]
        fn eval(z: f32) -> f32 {
            0.5 * z * (1.0 + tanh_f32(A * (z + B * z * z * z)))
        }
        #[inline(always)]
        fn deriv(z: f32) -> f32 {
            let th = tanh_f32(A * (z + B * z * z * z));
            let du = A * (1.0 + 3.0 * B * z * z);
            0.5 * (1.0 + th) + 0.5 * z * (1.0 - th * th) * du
        }
    }

    impl Act32 for Tanh {
        #[inline(always)]
        fn eval(z: f32) -> f32 {
            tanh_f32(z)
        }
        #[inline(always)]
        fn deriv(z: f32) -> f32 {
            let t = tanh_f32(z);
            1.0 - t * t
        }
    }
}

/// `with_act32!(act, A => body)`: `body` with the type `A` naming `act`'s [`Act32`] rule.
#[macro_export]
macro_rules! with_act32 {
    ($act:expr, $a:ident => $body:expr) => {
        match $act {
            $crate::nn::Activation::Identity => {
                type $a = $crate::nn::act::act32::Identity;
                $body
            }
            $crate::nn::Activation::Relu => {
                type $a = $crate::nn::act::act32::Relu;
                $body
            }
            $crate::nn::Activation::Silu => {
                type $a = $crate::nn::act::act32::Silu;
                $body
            }
            $crate::nn::Activation::Gelu => {
                type $a = $crate::nn::act::act32::Gelu;
                $body
            }
            $crate::nn::Activation::Tanh => {
                type $a = $crate::nn::act::act32::Tanh;
                $body
            }
        }
    };
}

impl Activation {
    /// The f32 value (one element; loops use [`with_act32!`]).
    pub fn eval_f32(self, z: f32) -> f32 {
        crate::with_act32!(self, A => <A as Act32>::eval(z))
    }

    /// The f32 derivative (ReLU: 0 at z = 0).
    pub fn deriv_f32(self, z: f32) -> f32 {
        crate::with_act32!(self, A => <A as Act32>::deriv(z))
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
