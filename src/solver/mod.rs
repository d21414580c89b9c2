//! The solver layer: a phase-plane problem (a grid, the cone `[L, U]` of allowed accelerations
//! at every state, a goal, a start) and everything computed from it, on a GPU ([`gpu`]) or its CPU
//! twin ([`cpu`]) behind one [`backend::Backend`]. It knows a model only through
//! [`cone::ConeModel`] (the constants of its cone clip) and [`cpu::common::DpParams`] (its goal).
//!
//! | module | what it holds |
//! | --- | --- |
//! | [`grid`] | the vertex-centred grid and its index |
//! | [`cone`] | the cone field `[L, U]` on the grid |
//! | [`dp`] | the cost-to-go: the semi-Lagrangian march and value iteration |
//! | [`extrapolate`] | Richardson extrapolation of two grids' values |
//! | [`rollout`] | the feedback law from a value field, rolled out from a state |
//! | [`reach`] | time-to-go, time-to-come and the funnel |
//! | [`stages`] | the WGSL compute stages, their bindings as data |
//! | [`backend`] | which backend runs a stage |
//! | [`cpu`], [`gpu`] | the twins |

pub mod backend;
pub mod cone;
pub mod cpu;
pub mod dp;
pub mod extrapolate;
pub mod gpu;
pub mod grid;
pub mod reach;
pub mod rollout;
pub mod stages;
