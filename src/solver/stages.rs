//! Each compute stage's bindings, described once as data.
//!
//! The wgpu bind-group layout is derived from [`Stage::bindings`] (`gpu::context`), and the CPU
//! twin of the stage (`cpu::<stage>`) takes its arguments in the same order. A test checks that the
//! WGSL source declares exactly these bindings, so the description cannot drift from the shader.

/// How a stage uses one binding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// A uniform buffer (small parameters).
    Uniform,
    /// A read-only storage buffer bound at a different offset for each dispatch (a per-dispatch
    /// step). Not a uniform: bound as one, the batched march never finished a pass at NT = 1024
    /// on llvmpipe (Mesa inlines uniform values into shader variants; the likely cause, not
    /// proven).
    ReadOnlyPerDispatch,
    /// A read-only storage buffer.
    ReadOnly,
    /// A read-write storage buffer (an output).
    ReadWrite,
}

/// One binding of a stage, at `@group(0) @binding(k)` where `k` is its position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    /// The WGSL variable name (and the CPU twin's argument name).
    pub name: &'static str,
    /// How the stage uses it.
    pub access: Access,
}

/// A compute stage: a WGSL file in `shaders/` with its CPU twin in `src/solver/cpu/` under the same stem.
#[derive(Clone, Copy, Debug)]
pub struct Stage {
    /// File stem, e.g. `cone`.
    pub name: &'static str,
    /// The `@compute` entry point and the CPU twin's function name.
    pub entry_point: &'static str,
    /// The stage's WGSL, without the shared prelude.
    pub source: &'static str,
    /// The bindings, in `@binding` order.
    pub bindings: &'static [Binding],
}

/// `shaders/common.wgsl`: prepended to every stage.
pub const COMMON_WGSL: &str = include_str!("../../shaders/common.wgsl");

/// `shaders/column_cone.wgsl`: the cone at a column of the radial and row tables, prepended
/// (after [`COMMON_WGSL`]) to the stages that bind `rows`.
pub const COLUMN_CONE_WGSL: &str = include_str!("../../shaders/column_cone.wgsl");

impl Stage {
    /// The complete WGSL module: the shared prelude, then the stage.
    pub fn module_source(&self) -> String {
        if self.bindings.iter().any(|b| b.name == "rows") {
            format!("{COMMON_WGSL}\n{COLUMN_CONE_WGSL}\n{}", self.source)
        } else {
            format!("{COMMON_WGSL}\n{}", self.source)
        }
    }
}

const fn binding(name: &'static str, access: Access) -> Binding {
    Binding { name, access }
}

/// The cone field: `[L, U]` and feasibility at every node of a band of rows.
pub const CONE_FIELD: Stage = Stage {
    name: "cone",
    entry_point: "cone_field",
    source: include_str!("../../shaders/cone.wgsl"),
    bindings: &[
        binding("cone", Access::Uniform),
        binding("grid", Access::Uniform),
        binding("radial", Access::ReadOnly),
        binding("rows", Access::ReadOnly),
        binding("lower", Access::ReadWrite),
        binding("upper", Access::ReadWrite),
        binding("feasible", Access::ReadWrite),
    ],
};

/// The march (`march.wgsl`, then `goal.wgsl` and `rim.wgsl`): the backup of one half-column of each instance of a batch (`step` changes per
/// dispatch, `instances` per pass).
pub const MARCH_COLUMN: Stage = Stage {
    name: "march",
    entry_point: "march_column",
    source: concat!(
        include_str!("../../shaders/march.wgsl"),
        "\n",
        include_str!("../../shaders/goal.wgsl"),
        "\n",
        include_str!("../../shaders/rim.wgsl"),
    ),
    bindings: &[
        binding("grid", Access::Uniform),
        binding("step", Access::ReadOnlyPerDispatch),
        binding("cones", Access::ReadOnly),
        binding("dps", Access::ReadOnly),
        binding("instances", Access::ReadOnly),
        binding("radial", Access::ReadOnly),
        binding("rows", Access::ReadOnly),
        binding("lower", Access::ReadOnly),
        binding("upper", Access::ReadOnly),
        binding("value", Access::ReadWrite),
        binding("policy", Access::ReadWrite),
        binding("rim", Access::ReadWrite),
        binding("residual", Access::ReadWrite),
    ],
};

/// The march's inputs at every node of a band of columns of every instance, built on the
/// device (bounds, start value, no control).
pub const MARCH_INIT: Stage = Stage {
    name: "march_init",
    entry_point: "march_init",
    source: include_str!("../../shaders/march_init.wgsl"),
    bindings: &[
        binding("grid", Access::Uniform),
        binding("step", Access::ReadOnlyPerDispatch),
        binding("cones", Access::ReadOnly),
        binding("dps", Access::ReadOnly),
        binding("radial", Access::ReadOnly),
        binding("rows", Access::ReadOnly),
        binding("lower", Access::ReadWrite),
        binding("upper", Access::ReadWrite),
        binding("value", Access::ReadWrite),
        binding("policy", Access::ReadWrite),
    ],
};

/// Value iteration: one Jacobi sweep.
pub const VI_SWEEP: Stage = Stage {
    name: "value_iteration",
    entry_point: "vi_sweep",
    source: include_str!("../../shaders/value_iteration.wgsl"),
    bindings: &[
        binding("cone", Access::Uniform),
        binding("grid", Access::Uniform),
        binding("dp", Access::Uniform),
        binding("lower", Access::ReadOnly),
        binding("upper", Access::ReadOnly),
        binding("value_in", Access::ReadOnly),
        binding("value_out", Access::ReadWrite),
        binding("policy", Access::ReadWrite),
        binding("residual", Access::ReadWrite),
    ],
};

/// Every stage, for tests and pipeline creation.
pub const ALL: &[Stage] = &[CONE_FIELD, MARCH_INIT, MARCH_COLUMN, VI_SWEEP];

#[cfg(test)]
mod tests {
    use super::*;

    /// The `@binding(k) var<...> name` declarations of a WGSL source, in order of k.
    fn declared_bindings(source: &str) -> Vec<(usize, Access, String)> {
        let mut out = Vec::new();
        for line in source.lines().map(str::trim) {
            let Some(rest) = line.strip_prefix("@group(0) @binding(") else {
                continue;
            };
            let (k, rest) = rest.split_once(')').unwrap();
            let access = if rest.contains("var<uniform>") {
                Access::Uniform
            } else if rest.contains("read_write") {
                Access::ReadWrite
            } else {
                Access::ReadOnly
            };
            let name = rest
                .split('>')
                .nth(1)
                .unwrap()
                .split(':')
                .next()
                .unwrap()
                .trim();
            out.push((k.parse().unwrap(), access, name.to_string()));
        }
        out
    }

    #[test]
    fn shaders_declare_the_described_bindings() {
        for stage in ALL {
            let declared = declared_bindings(stage.source);
            let described: Vec<_> = stage
                .bindings
                .iter()
                .enumerate()
                .map(|(k, b)| {
                    let access = match b.access {
                        Access::ReadOnlyPerDispatch => Access::ReadOnly,
                        a => a,
                    };
                    (k, access, b.name.to_string())
                })
                .collect();
            assert_eq!(declared, described, "stage {}", stage.name);
            assert!(stage.source.contains(&format!("fn {}(", stage.entry_point)));
        }
    }
}
