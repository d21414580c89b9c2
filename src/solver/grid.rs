//! The vertex-centred (θ, θ̇) grid and its one index formula.
//!
//! Node `(i, j)` sits at `θ_i = θmin + i Δθ`, `θ̇_j = θ̇min + j Δθ̇`; arrays are stored row-major with
//! row `j` = `θ̇_j` (shape `(ND, NT)`), so node `(i, j)` is element `j · NT + i`
//! ([`Grid::index`]; the WGSL twin is `node_index` in `shaders/common.wgsl`).

use serde::Serialize;

/// One axis of the grid: `n` nodes from `min` to `max` inclusive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Axis {
    /// First node's coordinate.
    pub min: f64,
    /// Last node's coordinate.
    pub max: f64,
    /// Number of nodes (>= 2).
    pub n: usize,
}

impl Axis {
    /// Node spacing.
    pub fn step(&self) -> f64 {
        (self.max - self.min) / (self.n - 1) as f64
    }

    /// Coordinate of node `k`.
    pub fn coord(&self, k: usize) -> f64 {
        self.min + k as f64 * self.step()
    }

    /// The node nearest to `x` (clamped to the axis).
    pub fn nearest(&self, x: f64) -> usize {
        let k = ((x - self.min) / self.step()).round();
        k.clamp(0.0, (self.n - 1) as f64) as usize
    }
}

/// The grid over the phase plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Grid {
    /// θ axis, rad (columns).
    pub theta: Axis,
    /// θ̇ axis, rad/s (rows).
    pub theta_dot: Axis,
}

impl Grid {
    /// Number of nodes along θ.
    pub fn nt(&self) -> usize {
        self.theta.n
    }

    /// Number of nodes along θ̇.
    pub fn nd(&self) -> usize {
        self.theta_dot.n
    }

    /// Total number of nodes.
    pub fn len(&self) -> usize {
        self.nt() * self.nd()
    }

    /// Never true: a valid grid has at least 2 × 2 nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Row-major element of node `(i, j)`: column `i` (θ), row `j` (θ̇).
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.nt() + i
    }

    /// The node nearest to a state `(θ, θ̇)`.
    pub fn nearest(&self, state: [f64; 2]) -> (usize, usize) {
        (
            self.theta.nearest(state[0]),
            self.theta_dot.nearest(state[1]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_are_vertex_centred_and_row_major() {
        let grid = Grid {
            theta: Axis {
                min: 0.0,
                max: 1.0,
                n: 5,
            },
            theta_dot: Axis {
                min: -2.0,
                max: 2.0,
                n: 3,
            },
        };
        assert_eq!(grid.theta.coord(0), 0.0);
        assert_eq!(grid.theta.coord(4), 1.0);
        assert_eq!(grid.theta.coord(1), 0.25);
        assert_eq!(grid.theta_dot.coord(1), 0.0);
        assert_eq!(grid.index(3, 2), 13);
        assert_eq!(grid.nearest([0.6, 1.4]), (2, 2));
        assert_eq!(grid.nearest([-5.0, 9.0]), (0, 2));
    }
}
