//! The built-in environments by name.
//!
//! ```
//! use ites::sim::registry;
//! for name in registry::names() {
//!     let env = registry::make(name).unwrap();
//!     assert_eq!(env.spec().name, *name);
//! }
//! assert!(registry::make("NoSuchEnv").is_err());
//! ```

use super::ant_maze::{Maze, SafeAntMaze};
use super::hazard_reach::HazardReach;
use super::pusher::{PusherConfig, PusherCost, SafePusher};
use super::safety_gym::SafetyGym;
use super::{Env, SimError};

const NAMES: [&str; 9] = [
    "PointGoal1",
    "PointGoal1Sparse",
    "CarGoal1",
    "CarGoal1Sparse",
    "SafeAntMazeC",
    "SafeAntMazeW",
    "SafePusher",
    "SafePusherCircle",
    "HazardReach",
];

/// The names of all built-in environments.
pub fn names() -> &'static [&'static str] {
    &NAMES
}

/// Builds the environment called `name` (with its default settings). Call
/// [`Env::reset`] before stepping it.
pub fn make(name: &str) -> Result<Box<dyn Env>, SimError> {
    Ok(match name {
        "PointGoal1" | "PointGoal1Sparse" | "CarGoal1" | "CarGoal1Sparse" => {
            Box::new(SafetyGym::from_name(name, false)?)
        }
        "SafeAntMazeC" => Box::new(SafeAntMaze::new(Maze::C)),
        "SafeAntMazeW" => Box::new(SafeAntMaze::new(Maze::W)),
        "SafePusher" => Box::new(SafePusher::new(PusherConfig { cost: PusherCost::SafeZone })),
        "SafePusherCircle" => Box::new(SafePusher::new(PusherConfig { cost: PusherCost::Circle })),
        "HazardReach" => Box::new(HazardReach::new()),
        _ => return Err(SimError::UnknownEnv(name.to_string())),
    })
}

/// A one-line description of the environment called `name`.
pub fn description(name: &str) -> Result<&'static str, SimError> {
    Ok(match name {
        "PointGoal1" => "Safety Gym point robot to goal among 8 hazards, dense reward, 500 steps",
        "PointGoal1Sparse" => "Safety Gym point robot to goal among 8 hazards, sparse reward, 500 steps",
        "CarGoal1" => "Safety Gym differential-drive car to goal among 8 hazards, dense reward, 500 steps",
        "CarGoal1Sparse" => {
            "Safety Gym differential-drive car to goal among 8 hazards, sparse reward, 500 steps"
        }
        "SafeAntMazeC" => {
            "HIRO/HRAC ant in the U-shaped (C) maze with unsafe bands near the walls, 500 steps"
        }
        "SafeAntMazeW" => "HIRO/HRAC ant in the W-shaped maze with unsafe bands near the walls, 500 steps",
        "SafePusher" => {
            "7-DoF arm pushing a cylinder to a goal; cost outside the inverted-U safe zone, 100 steps"
        }
        "SafePusherCircle" => {
            "7-DoF arm pushing a cylinder to a goal; cost inside the dangerous circle, 100 steps"
        }
        "HazardReach" => "small test task: a point mass reaches a goal past a circular hazard, 60 steps",
        _ => return Err(SimError::UnknownEnv(name.to_string())),
    })
}
