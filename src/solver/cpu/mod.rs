//! The CPU twins of the WGSL stages in `shaders/`: one file per stage under the same stem, with
//! the same names, the same bindings in the same order, and the same order of operations.
//! They are also the real fallback where no GPU is found. The module is a leaf: it depends only
//! on `cpu::common`, never on the rest of the crate (`runtime.rs` is the march's threading, apart
//! from the twin kernel in `march.rs`). The march's stage is three files on either side:
//! `march`, `goal` (the stage into the goal) and `rim` (each column's exact points), whose
//! WGSL twins are appended to one another into one module; `stage` holds the march's pure
//! functions of a stage's cone (their twins are in `march.wgsl`).

pub mod common;
pub mod cone;
pub mod goal;
pub mod lanes;
pub mod march;
pub mod march_init;
pub mod rim;
pub mod runtime;
pub mod stage;
pub mod value_iteration;
