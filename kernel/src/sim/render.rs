//! Top-down pictures of the environments (PNG), with trajectories drawn on them.
//!
//! An environment describes itself as a [`Scene`] of simple shapes in world xy; the
//! renderer rasterises it. (The rasteriser and PNG encoder are filled in by the
//! simulations work; this file owns the shared types.)

/// An RGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

/// What a shape stands for (chooses its default colour).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Wall,
    Hazard,
    Unsafe,
    Goal,
    Start,
    Robot,
    Object,
}

/// A filled shape in world xy.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    Rect { min: [f32; 2], max: [f32; 2], kind: Kind },
    Circle { center: [f32; 2], radius: f32, kind: Kind },
}

/// A top-down description of an environment.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Scene {
    /// World rectangle shown: [xmin, ymin] .. [xmax, ymax].
    pub min: [f32; 2],
    pub max: [f32; 2],
    /// Drawn in order (later shapes over earlier ones).
    pub shapes: Vec<Shape>,
}
