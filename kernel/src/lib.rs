//! ites: a deterministic, allocation-free kernel for ITES ("Imagine To Ensure Safety in
//! Hierarchical RL") and the simulations it is evaluated on.
//!
//! Layers, each depending only on the ones above it in this list:
//!
//! - [`math`]: seeded RNG streams, libm wrappers, fixed-order vector and matrix kernels;
//! - [`nn`]: layers and MLPs over one preallocated arena, forward/backward, Adam, losses;
//! - [`rl`]: replay rings, the TD3 learner, the PID Lagrangian;
//! - [`ites`]: the ITES agent: configuration, cost model, world model, adjacency network,
//!   manager, controller and the agent's face;
//! - [`sim`] (feature `sim`): the `Env` trait and the built-in rapier simulations. `sim` never
//!   imports the agent layers and the agent never imports `sim`;
//! - [`train`] (feature `sim`): the host loop that joins them for the built-in environments.

// Index loops over several parallel slices read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod ites;
pub mod math;
pub mod nn;
pub mod rl;
#[cfg(feature = "sim")]
pub mod sim;
#[cfg(feature = "sim")]
pub mod train;
