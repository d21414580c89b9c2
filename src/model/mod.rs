//! The models layer: physical problems whose phase plane the solver works in. Each model gives the
//! solver what [`crate::solver`] reads (the cone `[L, U]` at a state and on a grid, the goal, the
//! start) and keeps the rest of its physics (forces, the palm, plans, checks) to itself.
//!
//! - [`tipping`]: the block tipped on a palm, after Srinivasa, Erdmann and Mason (IROS 2005).
//! - [`rows`]: any phase-plane problem given by constraint rows `a·s̈ + b·ṡ² + d·ṡ + c <= 0`
//!   (time-optimal path parameterisation of a robot path, and the block as rows).

pub mod rows;
pub mod tipping;

pub use tipping::{Bounds, TippingModel};
