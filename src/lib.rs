//! # phasedp
//!
//! A dynamic-programming and reachability explorer for dynamic contact manipulation in the
//! projected `(θ, θ̇)` plane, after Srinivasa, Erdmann and Mason, "Using projected dynamics to plan
//! dynamic contact manipulation" (IROS 2005). A block on a flat palm is tipped from lying (θ = 0)
//! to standing (θ = π/2) while the pivot keeps rolling inside the friction cone.
//!
//! The crate is laid out by layer, each knowing only the ones below it:
//!
//! | layer | what it holds |
//! | --- | --- |
//! | [`jobs`] | the front door: one validated entry point per job, typed results that save their files |
//! | [`output`] | the files and figures of a job: staged output directories, `.npy` fields, PNG and GIF |
//! | [`model`] | the physical models; [`model::tipping`] is the block on the palm (scenario, cone in closed form, plans, physics check, live simulation) |
//! | [`solver`] | a phase-plane problem's grid, cone field, cost-to-go, feedback, reachable sets, on a GPU ([`solver::gpu`]) or its CPU twin ([`solver::cpu`]) behind [`solver::backend::Backend`] |
//!
//! Beside them, shared by every layer: [`error`], [`progress`], [`text`] (numbers for people),
//! [`npy`] (the `.npy` format) and [`input`].
//!
//! The front ends (the command line, a Python binding, a server) call [`jobs`]; the physics they
//! implement is written out in `docs/model.md`.
//!
//! ```
//! use phasedp::jobs;
//! use phasedp::model::tipping::scenario::Scenario;
//! use phasedp::progress::Silent;
//! use phasedp::solver::{backend::Backend, dp::SolveOptions};
//!
//! let mut scenario = Scenario::default();
//! scenario.apply_override("grid.size=[129, 129]")?;
//! let result = jobs::solve::solve(&scenario, &SolveOptions::default(), &Backend::Cpu, &Silent)?;
//! let exact = phasedp::model::tipping::bang_bang::optimum(&scenario).expect("the canonical block tips").time;
//! let v = result.start_cost_s.expect("the goal is reachable");
//! assert!(v > exact && v < 1.05 * exact); // the grid's V(start) is a little above the optimum
//! assert_eq!(result.value().len(), 129 * 129); // row-major (ND, NT), as cost_to_go.npy
//!
//! // Bad input is refused with one sentence naming the value.
//! let e = scenario.apply_override("contact.friction=-1").and_then(|_| scenario.validate());
//! assert!(e.unwrap_err().to_string().contains("contact.friction"));
//! # Ok::<(), phasedp::Error>(())
//! ```
//!
//! The model itself:
//!
//! ```
//! use phasedp::model::{tipping::scenario::Scenario, TippingModel};
//!
//! let model = TippingModel::new(&Scenario::default());
//! let b = model.bounds(0.0, 0.0).expect("rest is feasible in the canonical scenario");
//! assert!((b.lower + 237.2476).abs() < 1e-3 && (b.upper - 61.22449).abs() < 1e-4);
//! assert!(model.bounds(0.0, 19.0).is_none()); // spinning too fast: contact is lost
//! ```

#![warn(missing_docs)]

#[cfg(feature = "cli")]
pub mod cli;
pub mod error;
pub mod input;
pub mod jobs;
pub mod model;
pub mod npy;
pub mod output;
pub mod progress;
#[cfg(feature = "serve")]
pub mod serve;
pub mod solver;
pub mod text;

pub use error::{Error, Result};
