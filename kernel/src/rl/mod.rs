//! Reinforcement-learning core: replay rings, the TD3 learner, the PID Lagrangian.

#[cfg(feature = "bench")]
pub mod bench;
pub mod check;
pub mod pid;
pub mod record;
pub mod replay;
pub mod td3;

pub use pid::{CostWindow, PidConfig, PidLagrangian};
pub use replay::ReplayRing;
pub use td3::{
    Actor, Reduce, Td3, Td3Config, Td3Core, Td3Error, Td3Records, Td3Report, Td3Sizes, TwinCritic,
};
