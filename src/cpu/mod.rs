//! The CPU twins of the WGSL stages in `shaders/`: one file per stage under the same stem, with
//! the same names, the same bindings in the same order, and the same order of operations.
//! They are also the real fallback where no GPU is found.

pub mod common;
pub mod cone;
pub mod march;
pub mod value_iteration;
