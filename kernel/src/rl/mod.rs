//! Reinforcement-learning core: replay rings, the TD3 learner, the PID Lagrangian.

pub mod pid;
pub mod replay;

pub use pid::{CostWindow, PidConfig, PidLagrangian};
pub use replay::ReplayRing;
