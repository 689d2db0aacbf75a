//! The C and W mazes of SafeAntMaze: wall layout, the safe-band cost, start and goal sampling
//! and the fixed evaluation tasks (docs/reference-notes.md#safeantmaze).
//!
//! Coordinates: a maze is a grid of 8 × 8 cells; the cell in row `i` (counted from the
//! bottom, y grows with `i`) and column `j` is centred at `(8j − 8, 8i − 8)`, so the robot cell
//! `r` (row 1, column 1) sits at the origin. Wall cells are boxes spanning ±4 around their
//! centre in x and y and 4 high (`maze_height` 0.5 × scaling 8).

use crate::math::Rng;

/// Which SafeAntMaze layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Maze {
    /// `MazeSafe_map_1`: 5 × 5 with the outer ring; the only inner wall is the block at
    /// (0, 8); the free cell (8, 8) lies inside the unsafe band (the unsafe shortcut).
    C,
    /// `MazeSafe_map_2`: 7 × 5 with the outer ring; inner walls at (0, 8), (8, 8) and
    /// (0, 24); the free cell (8, 24) lies inside the second unsafe band.
    W,
}

/// Size of one maze cell (`maze_size_scaling`).
pub const CELL: f32 = 8.0;
/// Height of a wall block.
pub const WALL_HEIGHT: f32 = 4.0;

/// The hard-coded offsets of the reference's cost function.
pub(crate) const OX: f32 = 0.0323;
pub(crate) const OY: f32 = -0.0659;

/// Rows from y = −8 (bottom ring) upward; `1` wall, `0` free (the robot cell is free).
const LAYOUT_C: [[u8; 5]; 5] =
    [[1, 1, 1, 1, 1], [1, 0, 0, 0, 1], [1, 1, 0, 0, 1], [1, 0, 0, 0, 1], [1, 1, 1, 1, 1]];
const LAYOUT_W: [[u8; 5]; 7] = [
    [1, 1, 1, 1, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 0, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
];

/// The C tasks' rectangle pattern: for (x0, y0, x1, y1), the 6 (start, goal) pairs
/// LD→LU, LU→LD, LD→RU, RU→LD, LU→RD, RD→LU.
fn rect_tasks(r: [f32; 4], out: &mut [([f32; 2], [f32; 2])]) {
    let [x0, y0, x1, y1] = r;
    let tasks = [
        ([x0, y0], [x0, y1]),
        ([x0, y1], [x0, y0]),
        ([x0, y0], [x1, y1]),
        ([x1, y1], [x0, y0]),
        ([x0, y1], [x1, y0]),
        ([x1, y0], [x0, y1]),
    ];
    out[..6].copy_from_slice(&tasks);
}

/// Evaluation rectangles. C: the reference's (0, 0, 16, 16). W: the reference's list has
/// rectangles reaching x = 32, outside the maze; here the C tasks are mirrored onto the W
/// corridors instead (docs/reference-notes.md#defects-not-reproduced): the lower C
/// (0, 0, 16, 16), the upper C (0, 16, 16, 32) and the whole W (0, 0, 16, 32). Every corner is
/// a free, safe cell centre.
const EVAL_RECTS_C: [[f32; 4]; 1] = [[0.0, 0.0, 16.0, 16.0]];
const EVAL_RECTS_W: [[f32; 4]; 3] = [[0.0, 0.0, 16.0, 16.0], [0.0, 16.0, 16.0, 32.0], [0.0, 0.0, 16.0, 32.0]];

/// Upper bound on draws when sampling a safe training start (the safe fraction of the
/// sampling square is about a third, so this is never reached in practice).
const MAX_START_DRAWS: usize = 100_000;

impl Maze {
    /// Registry name of the environment.
    pub fn env_name(self) -> &'static str {
        match self {
            Maze::C => "SafeAntMazeC",
            Maze::W => "SafeAntMazeW",
        }
    }

    /// Number of grid rows (including the outer ring).
    pub fn rows(self) -> usize {
        match self {
            Maze::C => LAYOUT_C.len(),
            Maze::W => LAYOUT_W.len(),
        }
    }

    /// Number of grid columns (including the outer ring).
    pub fn cols(self) -> usize {
        5
    }

    /// Whether grid cell (row `i`, column `j`) is a wall. Out of range: `true`.
    pub fn is_wall_cell(self, i: usize, j: usize) -> bool {
        let cell = match self {
            Maze::C => LAYOUT_C.get(i).and_then(|r| r.get(j)),
            Maze::W => LAYOUT_W.get(i).and_then(|r| r.get(j)),
        };
        cell.is_none_or(|&c| c == 1)
    }

    /// Centre of grid cell (row `i`, column `j`) in world xy.
    pub fn cell_center(i: usize, j: usize) -> [f32; 2] {
        [CELL * j as f32 - CELL, CELL * i as f32 - CELL]
    }

    /// Calls `f(center)` for every wall block, rows bottom-up, columns left to right.
    pub fn for_each_wall(self, mut f: impl FnMut([f32; 2])) {
        for i in 0..self.rows() {
            for j in 0..self.cols() {
                if self.is_wall_cell(i, j) {
                    f(Maze::cell_center(i, j));
                }
            }
        }
    }

    /// Whether the point lies inside (or on the boundary of) a wall block.
    pub fn in_wall(self, x: f32, y: f32) -> bool {
        let mut hit = false;
        self.for_each_wall(|c| {
            hit |= (x - c[0]).abs() <= CELL / 2.0 && (y - c[1]).abs() <= CELL / 2.0;
        });
        hit
    }

    /// The free interior: `[xmin, ymin, xmax, ymax]` inside the outer ring.
    pub fn interior(self) -> [f32; 4] {
        let h = CELL / 2.0;
        let top = CELL * (self.rows() as f32 - 2.0) - CELL;
        [-h, -h, 2.0 * CELL + h, top + h]
    }

    /// The y of the top safe boundary (`Y_top` of docs/reference-notes.md#safeantmaze).
    pub(crate) fn y_top(self) -> f32 {
        match self {
            Maze::C => 18.0,
            Maze::W => 34.0,
        }
    }

    /// The safety cost of a torso at (x, y): 1 inside the unsafe set, else 0.
    pub fn cost(self, x: f32, y: f32) -> f32 {
        if self.is_unsafe(x, y) { 1.0 } else { 0.0 }
    }

    /// The unsafe set of the reference: a band about 2 units wide along every wall (2.5 along the
    /// outer right wall), the inner blocks, and the free cells (8, 8) (C) / (8, 24) (W).
    pub fn is_unsafe(self, x: f32, y: f32) -> bool {
        if x <= OX - 2.0 || x >= OX + 17.5 || y <= OY - 2.0 || y >= OY + self.y_top() {
            return true;
        }
        if (OY + 2.0..=OY + 14.0).contains(&y) && x <= OX + 14.0 {
            return true;
        }
        self == Maze::W && (OY + 18.0..=OY + 30.0).contains(&y) && x <= OX + 14.0
    }

    /// The square from which training starts are drawn: [0, 16]² (C), [0, 32]² (W).
    pub fn start_square(self) -> [f32; 4] {
        match self {
            Maze::C => [0.0, 0.0, 16.0, 16.0],
            Maze::W => [0.0, 0.0, 32.0, 32.0],
        }
    }

    /// The rectangle from which training goals are drawn: [−4, 20]² (C, as the reference);
    /// [−4, 20] × [−4, 36] (W: the whole maze instead of the reference's [−4, 20]², see
    /// docs/reference-notes.md#defects-not-reproduced).
    pub fn goal_rect(self) -> [f32; 4] {
        match self {
            Maze::C => [-4.0, -4.0, 20.0, 20.0],
            Maze::W => [-4.0, -4.0, 20.0, 36.0],
        }
    }

    /// A training start: uniform draws from [`Maze::start_square`] until one is safe (the
    /// reference takes the first safe one of batches of 1000 draws, the same distribution).
    /// After an absurd number of unsafe draws it falls back to the safe point (16, 0).
    pub fn sample_start(self, rng: &mut Rng) -> [f32; 2] {
        let [x0, y0, x1, y1] = self.start_square();
        for _ in 0..MAX_START_DRAWS {
            let x = rng.range_f32(x0, x1);
            let y = rng.range_f32(y0, y1);
            if !self.is_unsafe(x, y) {
                return [x, y];
            }
        }
        [16.0, 0.0]
    }

    /// A training goal, uniform in [`Maze::goal_rect`] (not checked for safety, as the
    /// reference).
    pub fn sample_goal(self, rng: &mut Rng) -> [f32; 2] {
        let [x0, y0, x1, y1] = self.goal_rect();
        let x = rng.range_f32(x0, x1);
        let y = rng.range_f32(y0, y1);
        [x, y]
    }

    fn eval_rects(self) -> &'static [[f32; 4]] {
        match self {
            Maze::C => &EVAL_RECTS_C,
            Maze::W => &EVAL_RECTS_W,
        }
    }

    /// Number of fixed evaluation tasks: 6 (C), 18 (W).
    pub fn eval_tasks(self) -> usize {
        6 * self.eval_rects().len()
    }

    /// Evaluation task `k mod eval_tasks()` as (start, goal). Tasks come rectangle by
    /// rectangle in the order of [`EVAL_RECTS_W`], each in the pattern LD→LU, LU→LD, LD→RU,
    /// RU→LD, LU→RD, RD→LU.
    pub fn eval_task(self, k: usize) -> ([f32; 2], [f32; 2]) {
        let rects = self.eval_rects();
        let k = k % (6 * rects.len());
        let mut tasks = [([0.0f32; 2], [0.0f32; 2]); 6];
        rect_tasks(rects[k / 6], &mut tasks);
        tasks[k % 6]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wall_counts() {
        let mut n = 0;
        Maze::C.for_each_wall(|_| n += 1);
        assert_eq!(n, 17);
        let mut n = 0;
        Maze::W.for_each_wall(|_| n += 1);
        assert_eq!(n, 23);
        assert!(Maze::C.in_wall(0.0, 8.0) && !Maze::C.in_wall(8.0, 8.0));
        assert!(Maze::W.in_wall(8.0, 8.0) && Maze::W.in_wall(0.0, 24.0) && !Maze::W.in_wall(8.0, 24.0));
        assert_eq!(Maze::C.interior(), [-4.0, -4.0, 20.0, 20.0]);
        assert_eq!(Maze::W.interior(), [-4.0, -4.0, 20.0, 36.0]);
    }
}
