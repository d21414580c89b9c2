//! # phasedp
//!
//! A dynamic-programming and reachability explorer for dynamic contact manipulation in the
//! projected `(θ, θ̇)` plane, after Srinivasa, Erdmann and Mason, "Using projected dynamics to plan
//! dynamic contact manipulation" (IROS 2005). A block on a flat palm is tipped from lying (θ = 0)
//! to standing (θ = π/2) while the pivot keeps rolling inside the friction cone.
//!
//! The grid work runs as WGSL compute stages through wgpu ([`gpu`]), each with a CPU twin
//! ([`cpu`]) that computes the same thing where there is no GPU; [`backend::Backend`] hides which.
//! Every front end (the command line, a Python binding, a server) calls the validated entry
//! points of [`jobs`]; the physics they implement is written out in `docs/model.md`.
//!
//! ```
//! use phasedp::{backend::Backend, dp::SolveOptions, jobs, progress::Silent, scenario::Scenario};
//!
//! let mut scenario = Scenario::default();
//! scenario.apply_override("grid.size=[129, 129]")?;
//! let result = jobs::solve::solve(&scenario, &SolveOptions::default(), &Backend::Cpu, &Silent)?;
//! let exact = phasedp::bang_bang::optimum(&scenario).expect("the canonical block tips").time;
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
//! use phasedp::{model::TippingModel, scenario::Scenario};
//!
//! let model = TippingModel::new(&Scenario::default());
//! let b = model.bounds(0.0, 0.0).expect("rest is feasible in the canonical scenario");
//! assert!((b.lower + 237.2476).abs() < 1e-3 && (b.upper - 61.22449).abs() < 1e-4);
//! assert!(model.bounds(0.0, 19.0).is_none()); // spinning too fast: contact is lost
//! ```

#![warn(missing_docs)]

pub mod backend;
pub mod bang_bang;
#[cfg(feature = "cli")]
pub mod cli;
pub mod cone;
pub mod cpu;
pub mod dp;
pub mod error;
pub mod extrapolate;
pub mod family;
pub mod gpu;
pub mod grid;
pub mod jobs;
pub mod live;
pub mod model;
pub mod npy;
pub mod output;
pub mod physics;
pub mod plan;
pub mod plot;
pub mod progress;
pub mod reach;
pub mod rollout;
pub mod scenario;
#[cfg(feature = "serve")]
pub mod serve;
pub mod stages;
pub mod sweep;

pub use error::{Error, Result};
