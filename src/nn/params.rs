//! The named parameter store: every parameter lives in one flat f32 buffer (so AdamW, clipping
//! and EMA are one dispatch each), with gradients and AdamW moments alongside. Kernels receive a
//! tensor's offset in their uniforms.

use super::{NnError, Tensor};
use crate::gpu::GpuContext;
use crate::util::Rng;

/// Where one named tensor lives in the flat vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamId {
    pub offset: usize,
    pub len: usize,
}

#[derive(Clone, Debug)]
pub struct ParamSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub id: ParamId,
}

/// Host-side layout and initial values, before upload.
#[derive(Clone, Debug, Default)]
pub struct ParamLayout {
    pub specs: Vec<ParamSpec>,
    pub values: Vec<f32>,
}

impl ParamLayout {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a tensor with the given initial values (`values.len()` = product of `shape`).
    pub fn add(&mut self, name: &str, shape: &[usize], values: Vec<f32>) -> ParamId {
        assert_eq!(values.len(), shape.iter().product::<usize>(), "initial values of {name} match its shape");
        assert!(self.specs.iter().all(|s| s.name != name), "parameter name {name} is unique");
        // Offsets are multiples of 4 so the vec4 kernels can read any tensor; the gaps stay zero.
        self.values.resize(self.values.len().next_multiple_of(4), 0.0);
        let id = ParamId { offset: self.values.len(), len: values.len() };
        self.values.extend(values);
        self.specs.push(ParamSpec { name: name.to_owned(), shape: shape.to_vec(), id });
        id
    }

    /// N(0, std^2) initial values.
    pub fn add_normal(&mut self, name: &str, shape: &[usize], std: f64, rng: &mut Rng) -> ParamId {
        let n = shape.iter().product();
        let v = (0..n).map(|_| (rng.normal() * std) as f32).collect();
        self.add(name, shape, v)
    }

    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// Parameters, gradients and AdamW moments on the device, each a [1, n] tensor.
pub struct ParamStore {
    pub specs: Vec<ParamSpec>,
    pub params: Tensor,
    pub grads: Tensor,
    pub m: Tensor,
    pub v: Tensor,
}

impl ParamStore {
    pub fn upload(ctx: &GpuContext, layout: &ParamLayout) -> Result<Self, NnError> {
        let n = layout.len();
        Ok(Self {
            specs: layout.specs.clone(),
            params: Tensor::from_host(ctx, "params", 1, n, &layout.values)?,
            grads: Tensor::zeros(ctx, "grads", 1, n),
            m: Tensor::zeros(ctx, "adam.m", 1, n),
            v: Tensor::zeros(ctx, "adam.v", 1, n),
        })
    }

    pub fn len(&self) -> usize {
        self.params.cols
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn find(&self, name: &str) -> Option<&ParamSpec> {
        self.specs.iter().find(|s| s.name == name)
    }
}
