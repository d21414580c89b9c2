//! Physical models whose phase plane the explorer works in.

pub mod tipping;

pub use tipping::{Bounds, TippingModel};
