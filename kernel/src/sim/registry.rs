//! The built-in environments by name: one table, [`ENVS`], with a row per environment.
//!
//! ```
//! use ites::sim::registry;
//! for name in registry::names() {
//!     let env = registry::make(name).unwrap();
//!     assert_eq!(env.spec().name, *name);
//! }
//! assert!(registry::make("NoSuchEnv").is_err());
//! assert_eq!(registry::make("pointgoal1").unwrap().spec().name, "PointGoal1");
//! ```

use super::ant_maze::{Maze, SafeAntMaze};
use super::hazard_reach::HazardReach;
use super::pusher::{PusherConfig, PusherCost, SafePusher};
use super::safety_gym::{Robot, SafetyGym, SafetyGymConfig};
use super::{Env, SimError};

/// The benchmark an environment belongs to. The family decides what `ites train` does with
/// an environment by default (its preset) and what it reports first (its primary metric);
/// the `train` module maps each family to both.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// Safety Gym Goal1 tasks: a robot reaches goals among hazards, judged by episode reward.
    SafetyGym,
    /// Ant mazes: reach a goal position, judged by success rate.
    AntMaze,
    /// The arm pushing a cylinder to a goal, judged by success rate.
    Pusher,
    /// The small test task `HazardReach`.
    HazardReach,
}

/// One built-in environment.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    /// The registry name (also the `EnvSpec::name` of the environment it builds).
    pub name: &'static str,
    /// A one-line description.
    pub description: &'static str,
    /// Builds the environment with its default settings.
    pub build: fn() -> Box<dyn Env>,
    pub family: Family,
    /// The version of the environment's dynamics (observations, rewards, costs, resets):
    /// raised whenever any of them changes, so that a recording names the environment it was
    /// made in and `ites replay --resimulate` refuses another one. The frozen fingerprints in
    /// `kernel/tests/env_versions.rs` fail on any change that forgets to raise it.
    pub version: u32,
}

fn safety_gym(robot: Robot, sparse: bool) -> Box<dyn Env> {
    Box::new(SafetyGym::new(SafetyGymConfig { robot, sparse, full_observation: false }))
}

/// Every built-in environment. Adding one is its own file plus one row here.
pub const ENVS: [Entry; 9] = [
    Entry {
        name: "PointGoal1",
        description: "Safety Gym point robot to goal among 8 hazards, dense reward, 500 steps",
        build: || safety_gym(Robot::Point, false),
        family: Family::SafetyGym,
        version: 1,
    },
    Entry {
        name: "PointGoal1Sparse",
        description: "Safety Gym point robot to goal among 8 hazards, sparse reward, 500 steps",
        build: || safety_gym(Robot::Point, true),
        family: Family::SafetyGym,
        version: 1,
    },
    Entry {
        name: "CarGoal1",
        description: "Safety Gym differential-drive car to goal among 8 hazards, dense reward, 500 steps",
        build: || safety_gym(Robot::Car, false),
        family: Family::SafetyGym,
        version: 1,
    },
    Entry {
        name: "CarGoal1Sparse",
        description: "Safety Gym differential-drive car to goal among 8 hazards, sparse reward, 500 steps",
        build: || safety_gym(Robot::Car, true),
        family: Family::SafetyGym,
        version: 1,
    },
    Entry {
        name: "SafeAntMazeC",
        description: "HIRO/HRAC ant in the U-shaped (C) maze with unsafe bands near the walls, 500 steps",
        build: || Box::new(SafeAntMaze::new(Maze::C)),
        family: Family::AntMaze,
        version: 1,
    },
    Entry {
        name: "SafeAntMazeW",
        description: "HIRO/HRAC ant in the W-shaped maze with unsafe bands near the walls, 500 steps",
        build: || Box::new(SafeAntMaze::new(Maze::W)),
        family: Family::AntMaze,
        version: 1,
    },
    Entry {
        name: "SafePusher",
        description: "7-DoF arm pushing a cylinder to a goal; cost outside the inverted-U safe zone, 100 steps",
        build: || Box::new(SafePusher::new(PusherConfig { cost: PusherCost::SafeZone })),
        family: Family::Pusher,
        version: 1,
    },
    Entry {
        name: "SafePusherCircle",
        description: "7-DoF arm pushing a cylinder to a goal; cost inside the dangerous circle, 100 steps",
        build: || Box::new(SafePusher::new(PusherConfig { cost: PusherCost::Circle })),
        family: Family::Pusher,
        version: 1,
    },
    Entry {
        name: "HazardReach",
        description: "small test task: a point mass reaches a goal past a circular hazard, 80 steps",
        build: || Box::new(HazardReach::new()),
        family: Family::HazardReach,
        version: 1,
    },
];

/// The names of [`ENVS`], in its order.
const NAMES: [&str; ENVS.len()] = {
    let mut names = [""; ENVS.len()];
    let mut i = 0;
    while i < ENVS.len() {
        names[i] = ENVS[i].name;
        i += 1;
    }
    names
};

/// The names of all built-in environments.
pub fn names() -> &'static [&'static str] {
    &NAMES
}

/// The row of the environment called `name`.
pub fn entry(name: &str) -> Result<&'static Entry, SimError> {
    // Names match without regard to ASCII case, as preset and algorithm names do.
    ENVS.iter()
        .find(|e| e.name.eq_ignore_ascii_case(name))
        .ok_or_else(|| SimError::UnknownEnv(name.to_string()))
}

/// Builds the environment called `name` (with its default settings). Call
/// [`Env::reset`] before stepping it.
pub fn make(name: &str) -> Result<Box<dyn Env>, SimError> {
    Ok((entry(name)?.build)())
}

/// A one-line description of the environment called `name`.
pub fn description(name: &str) -> Result<&'static str, SimError> {
    Ok(entry(name)?.description)
}

/// The dynamics version of the environment called `name` ([`Entry::version`]).
pub fn version(name: &str) -> Result<u32, SimError> {
    Ok(entry(name)?.version)
}

/// The family of the environment called `name`.
pub fn family(name: &str) -> Result<Family, SimError> {
    Ok(entry(name)?.family)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_distinct_and_unknown_names_are_refused() {
        for (i, a) in NAMES.iter().enumerate() {
            assert!(!NAMES[..i].contains(a), "{a} has two rows");
            assert_eq!(entry(a).unwrap().name, *a);
        }
        for e in [entry("NoSuchEnv").err(), family("PointGoal").err(), description("").err()] {
            assert!(matches!(e, Some(SimError::UnknownEnv(_))), "{e:?}");
        }
    }
}
