//! Named intermediate tensors of one forward pass, recorded only when a [`Trace`] is passed (parity tests,
//! `drivestack inspect hf`). Names follow the reference's (`vision.block.{i}.out`, `text.layer.{i}.in`, ...).

use std::collections::BTreeMap;

use burn::tensor::Tensor;

use crate::weights::HostTensor;

/// A map from intermediate name to host tensor.
#[derive(Debug, Default, Clone)]
pub struct Trace {
    /// The recorded tensors.
    pub tensors: BTreeMap<String, HostTensor>,
}

impl Trace {
    /// An empty trace.
    pub fn new() -> Self {
        Self::default()
    }

    /// Copies `t` to the host under `name` (replacing an earlier entry).
    pub fn put<const D: usize>(&mut self, name: impl Into<String>, t: &Tensor<D>) {
        self.tensors.insert(name.into(), HostTensor::from_tensor(t.clone()));
    }

    /// The tensor recorded under `name`.
    pub fn get(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }
}
