//! The ITES agent: configuration and presets, cost model, world model, adjacency network,
//! manager, controller, and the agent's face (`Agent`).
//!
//! This layer never imports `sim`: the agent knows observations, goals, rewards and costs,
//! never a physics engine.

pub mod adjacency;
pub mod agent;
#[cfg(feature = "bench")]
pub mod bench;
pub mod checkpoint;
pub mod config;
mod config_text;
pub mod controller;
pub mod cost_model;
pub mod error;
pub mod imagination;
pub mod manager;
pub mod telemetry;
pub mod view;
pub mod world_model;

pub use agent::{ActInfo, Agent, Mode, Transition, UpdateReport};
pub use config::{Algo, Config, Preset, Task};
pub use error::{CheckpointErrorKind, Error};
