//! The 3D viewing channel `/ites/scene` (`foxglove.SceneUpdate` in JSON), which Foxglove and
//! Lichtblick show without plugins (feature `sim`: the built-in environments' scenes).
//!
//! A built-in environment describes itself as a [`Scene`] of flat shapes in world xy; here
//! they become primitives of two entities in the frame `world` (z up):
//! - `world`: what does not move in an episode (walls as boxes, hazards and unsafe regions as
//!   translucent discs or slabs, the start marker), published when a drawn episode begins;
//! - `agent`: the robot (a sphere), a pushed object, the goal (a green disc) and the current
//!   subgoal (a sphere coloured from green to red by its risk, the cost model's probability
//!   that it is unsafe; purple where there is no cost model), published after every step.
//!
//! Both are written with `write!` into the recorder's buffer; a message's length is bounded
//! by [`scene_max`] from the number of shapes.

pub const SCENE_SCHEMA_NAME: &str = "foxglove.SceneUpdate";

/// The JSON Schema embedded for `/ites/scene`: the part of `foxglove.SceneUpdate` these
/// messages use (every message also validates against Foxglove's published schema; tested).
pub const SCENE_SCHEMA: &str = r##"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"foxglove.SceneUpdate","description":"An update to the entities displayed in a 3D scene (the fields ites writes; see Foxglove's foxglove.SceneUpdate)","type":"object","$defs":{"time":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"vec3":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]},"pose":{"type":"object","properties":{"position":{"$ref":"#/$defs/vec3"},"orientation":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}},"required":["position","orientation"]},"color":{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]},"box":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"size":{"$ref":"#/$defs/vec3"},"color":{"$ref":"#/$defs/color"}},"required":["pose","size","color"]},"cylinder":{"type":"object","properties":{"pose":{"$ref":"#/$defs/pose"},"size":{"$ref":"#/$defs/vec3"},"bottom_scale":{"type":"number"},"top_scale":{"type":"number"},"color":{"$ref":"#/$defs/color"}},"required":["pose","size","bottom_scale","top_scale","color"]}},"properties":{"deletions":{"type":"array"},"entities":{"type":"array","items":{"type":"object","properties":{"timestamp":{"$ref":"#/$defs/time"},"frame_id":{"type":"string"},"id":{"type":"string"},"lifetime":{"$ref":"#/$defs/time"},"frame_locked":{"type":"boolean"},"metadata":{"type":"array","items":{"type":"object","properties":{"key":{"type":"string"},"value":{"type":"string"}},"required":["key","value"]}},"arrows":{"type":"array"},"cubes":{"type":"array","items":{"$ref":"#/$defs/box"}},"spheres":{"type":"array","items":{"$ref":"#/$defs/box"}},"cylinders":{"type":"array","items":{"$ref":"#/$defs/cylinder"}},"lines":{"type":"array"},"triangles":{"type":"array"},"texts":{"type":"array"},"models":{"type":"array"}},"required":["timestamp","frame_id","id","lifetime","frame_locked","metadata","arrows","cubes","spheres","cylinders","lines","triangles","texts","models"]}}},"required":["deletions","entities"]}"##;

#[cfg(feature = "sim")]
pub use draw::*;

#[cfg(feature = "sim")]
mod draw {
    use std::io::Write;

    use ites::sim::render::{Kind, Rgb, Scene, Shape};

    use crate::log::time;

    /// Bytes of one primitive at most, and of an entity's frame around its primitives.
    const PRIM_MAX: usize = 420;
    const ENTITY_MAX: usize = 400;

    /// Upper bound of a scene message with `shapes` shapes (and the subgoal).
    pub fn scene_max(shapes: usize) -> usize {
        ENTITY_MAX + (shapes + 1) * PRIM_MAX
    }

    /// Whether a shape belongs to the `agent` entity (it moves within an episode).
    pub fn moves(s: &Shape) -> bool {
        let k = match s {
            Shape::Rect { kind, .. } | Shape::Circle { kind, .. } => *kind,
        };
        matches!(k, Kind::Robot | Kind::Object | Kind::Goal)
    }

    struct Num(f32);

    impl core::fmt::Display for Num {
        fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
            // Coordinates are finite in a built-in scene; a non-finite one is drawn at 0.
            let v = if self.0.is_finite() { self.0 } else { 0.0 };
            write!(f, "{v:e}")
        }
    }

    fn color(out: &mut Vec<u8>, c: Rgb, a: f32) {
        let _ = write!(
            out,
            r#"{{"r":{},"g":{},"b":{},"a":{}}}"#,
            Num(c.0 as f32 / 255.0),
            Num(c.1 as f32 / 255.0),
            Num(c.2 as f32 / 255.0),
            Num(a)
        );
    }

    fn pose(out: &mut Vec<u8>, x: f32, y: f32, z: f32) {
        let _ = write!(
            out,
            r#"{{"position":{{"x":{},"y":{},"z":{}}},"orientation":{{"x":0,"y":0,"z":0,"w":1}}}}"#,
            Num(x),
            Num(y),
            Num(z)
        );
    }

    fn solid(out: &mut Vec<u8>, (x, y, z): (f32, f32, f32), (sx, sy, sz): (f32, f32, f32), c: Rgb, a: f32) {
        out.extend_from_slice(br#"{"pose":"#);
        pose(out, x, y, z);
        let _ = write!(out, r#","size":{{"x":{},"y":{},"z":{}}},"color":"#, Num(sx), Num(sy), Num(sz));
        color(out, c, a);
        out.push(b'}');
    }

    fn cylinder(out: &mut Vec<u8>, (x, y, z): (f32, f32, f32), (d, h): (f32, f32), c: Rgb, a: f32) {
        out.extend_from_slice(br#"{"pose":"#);
        pose(out, x, y, z);
        let _ = write!(
            out,
            r#","size":{{"x":{},"y":{},"z":{}}},"bottom_scale":1,"top_scale":1,"color":"#,
            Num(d),
            Num(d),
            Num(h)
        );
        color(out, c, a);
        out.push(b'}');
    }

    /// Writes `"cubes":[…],"spheres":[…],"cylinders":[…]` for `shapes` (and the subgoal sphere).
    fn primitives<'a>(
        out: &mut Vec<u8>,
        shapes: impl Iterator<Item = &'a Shape> + Clone,
        extent: f32,
        subgoal: Option<([f32; 2], f32)>,
    ) {
        let wall_h = 0.04 * extent;
        let flat = 0.004 * extent;
        let is_box = |s: &&Shape| matches!(s, Shape::Rect { .. });
        let is_ball = |s: &&Shape| matches!(s, Shape::Circle { kind: Kind::Robot, .. });
        // Cubes: rectangles (walls stand up; unsafe regions and other areas are flat slabs).
        out.extend_from_slice(br#""cubes":["#);
        let mut first = true;
        for s in shapes.clone().filter(is_box) {
            if let Shape::Rect { min, max, kind } = s {
                if !first {
                    out.push(b',');
                }
                first = false;
                let (c, a) = kind.style();
                let h = if *kind == Kind::Wall { wall_h } else { flat };
                let (cx, cy) = (0.5 * (min[0] + max[0]), 0.5 * (min[1] + max[1]));
                solid(out, (cx, cy, 0.5 * h), (max[0] - min[0], max[1] - min[1], h), c, a);
            }
        }
        // Spheres: the robot and the subgoal.
        out.extend_from_slice(br#"],"spheres":["#);
        let mut first = true;
        for s in shapes.clone().filter(is_ball) {
            if let Shape::Circle { center, radius, kind } = s {
                if !first {
                    out.push(b',');
                }
                first = false;
                let (c, a) = kind.style();
                let d = 2.0 * radius;
                solid(out, (center[0], center[1], *radius), (d, d, d), c, a);
            }
        }
        if let Some((p, risk)) = subgoal {
            if !first {
                out.push(b',');
            }
            let d = 0.03 * extent;
            let c = if risk.is_finite() {
                let r = risk.clamp(0.0, 1.0);
                Rgb((255.0 * r) as u8, (200.0 * (1.0 - r)) as u8, 40)
            } else {
                Rgb(150, 60, 200)
            };
            solid(out, (p[0], p[1], 0.5 * d), (d, d, d), c, 0.8);
        }
        // Cylinders: the other circles (hazards, goals, start, objects) as discs or pucks.
        out.extend_from_slice(br#"],"cylinders":["#);
        let mut first = true;
        for s in shapes.filter(|s| !is_box(s) && !is_ball(s)) {
            if let Shape::Circle { center, radius, kind } = s {
                if !first {
                    out.push(b',');
                }
                first = false;
                let (c, a) = kind.style();
                let h = if *kind == Kind::Object { *radius } else { flat };
                cylinder(out, (center[0], center[1], 0.5 * h), (2.0 * radius, h), c, a);
            }
        }
        out.push(b']');
    }

    /// The scene's largest side (the unit of heights and marker sizes).
    pub fn extent(scene: &Scene) -> f32 {
        (scene.max[0] - scene.min[0]).max(scene.max[1] - scene.min[1]).max(1e-3)
    }

    /// One `foxglove.SceneUpdate` with one entity `id` made of the shapes of `scene` that
    /// [`moves`] (`agent`) or does not (`world`), stamped `ns`, and for `agent` the subgoal.
    pub fn scene_update(
        out: &mut Vec<u8>,
        ns: u64,
        scene: &Scene,
        agent: bool,
        subgoal: Option<([f32; 2], f32)>,
    ) {
        let id = if agent { "agent" } else { "world" };
        out.extend_from_slice(br#"{"deletions":[],"entities":[{"timestamp":"#);
        time(out, ns);
        let _ = write!(
            out,
            r#","frame_id":"world","id":"{id}","lifetime":{{"sec":0,"nsec":0}},"frame_locked":false,"metadata":[],"arrows":[],"#
        );
        let shapes = scene.shapes.iter().filter(move |s| moves(s) == agent);
        primitives(out, shapes, extent(scene), if agent { subgoal } else { None });
        out.extend_from_slice(br#","lines":[],"triangles":[],"texts":[],"models":[]}]}"#);
    }
}

#[cfg(all(test, feature = "sim"))]
mod tests {
    use super::*;
    use ites::sim::render::{Kind, Scene, Shape};

    #[test]
    fn messages_parse_and_fit_their_bounds() {
        let scene = Scene {
            min: [-1.0, -1.0],
            max: [1.0, 1.0],
            shapes: vec![
                Shape::Rect { min: [-1.0, -1.0], max: [1.0, -0.9], kind: Kind::Wall },
                Shape::Rect { min: [-0.5, -0.5], max: [0.5, 0.5], kind: Kind::Unsafe },
                Shape::Circle { center: [0.3, 0.2], radius: 0.1, kind: Kind::Hazard },
                Shape::Circle { center: [0.9, 0.9], radius: 0.05, kind: Kind::Goal },
                Shape::Circle { center: [-123456.7, 0.1], radius: 0.04, kind: Kind::Robot },
                Shape::Circle { center: [0.0, 0.1], radius: 0.04, kind: Kind::Object },
            ],
        };
        for agent in [false, true] {
            let mut b = Vec::new();
            scene_update(&mut b, 12_345_678_901, &scene, agent, Some(([0.1, -0.2], f32::NAN)));
            let n = scene.shapes.iter().filter(|s| moves(s) == agent).count();
            assert!(b.len() <= scene_max(n), "{} > {}", b.len(), scene_max(n));
            let s = String::from_utf8(b).unwrap();
            assert!(s.contains(r#""timestamp":{"sec":12,"nsec":345678901}"#), "{s}");
            assert_eq!(s.matches('{').count(), s.matches('}').count());
        }
    }
}
