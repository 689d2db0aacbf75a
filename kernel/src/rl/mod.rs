//! Reinforcement-learning core: replay rings, the TD3 learner, the PID Lagrangian.

pub mod bench;
pub mod pid;
pub mod replay;
pub mod td3;

pub use pid::{CostWindow, PidConfig, PidLagrangian};
pub use replay::ReplayRing;
pub use td3::{Actor, Reduce, Td3, Td3Config, Td3Error, Td3Report, TwinCritic};
