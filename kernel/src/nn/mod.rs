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
//! A TD3-style actor loss `−mean Q(s, π(s))`, differentiated through the critic into the
//! actor only:
//!
//! ```
//! use ites::math::Rng;
//! use ites::nn::{AdamConfig, Mlp, MlpSpec, OutAct};
//!
//! let (s_dim, a_dim, batch) = (3, 2, 4);
//! let mut rng = Rng::stream(1, "doc");
//! let actor_spec = MlpSpec::new(s_dim, &[16, 16], a_dim).out_act(OutAct::ScaledTanh(vec![1.0; a_dim]));
//! let mut actor = Mlp::new(&actor_spec, batch, 1, &mut rng);
//! let mut critic = Mlp::new(&MlpSpec::new(s_dim + a_dim, &[16, 16], 1), batch, 1, &mut rng);
//! let s = vec![0.5f32; batch * s_dim];
//!
//! let a = actor.forward(0, &s, batch).to_vec();
//! // Critic input [s, a], written straight into the slot.
//! let input = critic.input_mut(0, batch);
//! for r in 0..batch {
//!     input[r * (s_dim + a_dim)..][..s_dim].copy_from_slice(&s[r * s_dim..][..s_dim]);
//!     input[r * (s_dim + a_dim) + s_dim..][..a_dim].copy_from_slice(&a[r * a_dim..][..a_dim]);
//! }
//! critic.forward_staged(0, batch);
//! let dq = vec![-1.0 / batch as f32; batch]; // d(−mean Q)/dQ
//! let mut dsa = vec![0.0; batch * (s_dim + a_dim)];
//! critic.backward(0, &dq, Some(&mut dsa), false); // no critic parameter gradients
//! let mut da = vec![0.0; batch * a_dim];
//! for r in 0..batch {
//!     da[r * a_dim..][..a_dim].copy_from_slice(&dsa[r * (s_dim + a_dim) + s_dim..][..a_dim]);
//! }
//! actor.zero_grad();
//! actor.backward(0, &da, None, true);
//! actor.adam_step(&AdamConfig::new(1e-4));
//! assert_eq!(actor.adam_steps(), 1);
//! ```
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
pub use spec::{Init, MlpSizes, MlpSpec, SpecError, dense_param_count};

#[cfg(test)]
mod tests;
