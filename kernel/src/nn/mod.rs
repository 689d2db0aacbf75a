//! Neural networks over one preallocated arena: layers, MLPs, ensembles, Adam, losses.
//!
//! - [`MlpSpec`] describes a network (widths, activations, init); [`Mlp`] owns one arena with
//!   its parameters, gradients, Adam moments and the activations of a fixed number of
//!   *slots*, each able to hold one forward pass of up to a fixed number of rows.
//! - [`Mlp::forward`] / [`Mlp::backward`] work slot by slot, so chains of networks (and the
//!   same network called several times) are differentiated end to end: forward each call in
//!   its own slot, then back-propagate the slots in reverse order, passing each `dx` on as
//!   the previous call's `dy`. Parameter gradients accumulate until [`Mlp::zero_grad`].
//! - [`Ensemble`]: E members of one spec; each row of a batch goes to one member, and each
//!   member computes forward and backward only for its own rows.
//! - [`AdamConfig`] / [`Mlp::adam_step`]: Adam with PyTorch's semantics, plus per-layer L2 on
//!   weights; [`Mlp::polyak_from`] for target networks.
//! - [`loss`]: Huber, MSE, BCE (logits and probabilities), the world model's Gaussian NLL.
//!
//! Layout conventions: batches are row-major `rows × width`; weights are stored transposed
//! (`wt[k·out + o] = W[o][k]`), as [`crate::math::gemm`] wants. Matrix products use the
//! fixed-order kernels of [`crate::math::gemm`], activations the `libm` functions of
//! [`activation`], so results are the same bits everywhere. After construction nothing here
//! allocates. Wrong slice lengths and out-of-range slots are programming errors and panic
//! with a message; the agent validates user input before it reaches this layer.

pub mod activation;
mod ensemble;
pub mod loss;
mod mlp;
pub mod optim;
mod spec;
mod stack;

pub use activation::{Activation, OutAct};
pub use ensemble::Ensemble;
pub use mlp::Mlp;
pub use optim::AdamConfig;
pub use spec::{Init, MlpSpec, SpecError};

#[cfg(test)]
mod tests;
