//! The scenario: every physical and numerical setting of a run, with the defaults of docs/model.md (section 10).
//!
//! A scenario is read from a TOML file (every key optional), then `--set KEY=VALUE` overrides are
//! applied on top, then the whole is validated. Keys are handled one by one in [`Scenario::set`],
//! so an unknown key or a value of the wrong type is rejected with a sentence that names it.

use crate::error::{Error, Result};
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;
use std::path::Path;

/// The block: a uniform rectangle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Block {
    /// `l`, m: its side along the palm when lying flat.
    pub length: f64,
    /// `w`, m: its height when lying flat.
    pub width: f64,
    /// `m`, kg (only forces depend on it).
    pub mass: f64,
}

/// The contact between block and palm.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Contact {
    /// Coulomb friction coefficient `μ` (dimensionless).
    pub friction: f64,
}

/// The palm: a horizontal line that cannot rotate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Palm {
    /// `(a1, a2)`, m/s²: `|q̈1| <= a1`, `|q̈2| <= a2`.
    pub max_accel: [f64; 2],
}

/// The world.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct World {
    /// `g`, m/s², pointing down.
    pub gravity: f64,
}

/// The start state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Start {
    /// `(θ rad, θ̇ rad/s)`.
    pub state: [f64; 2],
}

/// The goal set: `θ >= theta_min` and `theta_dot[0] <= θ̇ <= theta_dot[1]`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Goal {
    /// rad.
    pub theta_min: f64,
    /// rad/s.
    pub theta_dot: [f64; 2],
}

/// The vertex-centred grid over the (θ, θ̇) plane.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridSpec {
    /// `[θmin, θmax]`, rad.
    pub theta: [f64; 2],
    /// `[θ̇min, θ̇max]`, rad/s.
    pub theta_dot: [f64; 2],
    /// Nodes along θ, along θ̇.
    pub size: [usize; 2],
}

/// Dynamic-programming settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Dp {
    /// Number of discrete controls spread evenly over `[L, U]` at each state.
    pub controls: usize,
}

/// Margins a plan (and a policy) keeps from the limits of the contact and the palm: the cone is
/// computed with `μ (1 − friction)`, the palm bounds `a (1 − palm_accel)`, a contact force
/// whose normal part is at least `normal_force`, and braking that a block `speed` faster could
/// still apply. All zero (the default) is the physical limit.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Margin {
    /// Fraction of μ held back, in [0, 1).
    pub friction: f64,
    /// The least normal force a plan keeps, N.
    pub normal_force: f64,
    /// Fraction of the palm's acceleration bounds held in reserve, in [0, 1).
    pub palm_accel: f64,
    /// rad/s: the plan brakes no harder than a block this much faster could, and stays this far
    /// below the maximum velocity curve ([`crate::model::TippingModel::bounds`]), so that a
    /// tracking law has braking to spare for a block that runs ahead (plans and the grid's cone).
    pub speed: f64,
}

impl Margin {
    /// No margin: the physical limit.
    pub const NONE: Margin = Margin {
        friction: 0.0,
        normal_force: 0.0,
        palm_accel: 0.0,
        speed: 0.0,
    };

    /// Whether every margin is zero.
    pub fn is_none(&self) -> bool {
        *self == Margin::NONE
    }
}

/// A whole scenario, in the nesting of the TOML file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scenario {
    /// The block.
    pub block: Block,
    /// The contact.
    pub contact: Contact,
    /// The palm.
    pub palm: Palm,
    /// The world.
    pub world: World,
    /// The start state.
    pub start: Start,
    /// The goal set.
    pub goal: Goal,
    /// The grid.
    pub grid: GridSpec,
    /// The DP settings.
    pub dp: Dp,
    /// The margins plans keep from the limits.
    pub margin: Margin,
}

impl Default for Scenario {
    /// The canonical scenario of docs/model.md.
    fn default() -> Self {
        Scenario {
            block: Block {
                length: 0.10,
                width: 0.08,
                mass: 0.2,
            },
            contact: Contact { friction: 1.5 },
            palm: Palm {
                max_accel: [15.0, 5.0],
            },
            world: World { gravity: 9.81 },
            start: Start { state: [0.0, 0.0] },
            goal: Goal {
                theta_min: FRAC_PI_2 - 0.02,
                theta_dot: [0.0, 1.0],
            },
            grid: GridSpec {
                theta: [0.0, FRAC_PI_2],
                theta_dot: [-20.0, 20.0],
                size: [1024, 1024],
            },
            dp: Dp { controls: 10 },
            margin: Margin::NONE,
        }
    }
}

/// Every key a scenario may set, dotted as in `--set`.
pub const KEYS: &[&str] = &[
    "block.length",
    "block.width",
    "block.mass",
    "contact.friction",
    "palm.max_accel",
    "world.gravity",
    "start.state",
    "goal.theta_min",
    "goal.theta_dot",
    "grid.theta",
    "grid.theta_dot",
    "grid.size",
    "dp.controls",
    "margin.friction",
    "margin.normal_force",
    "margin.palm_accel",
    "margin.speed",
];

/// The most nodes along one grid axis (keeps every index in `u32` on the GPU).
pub const MAX_AXIS_NODES: usize = 1 << 20;

/// The most discrete controls per state (the work of a backup grows with them).
pub const MAX_CONTROLS: usize = 1000;

/// The largest scenario file read (a scenario is a few hundred bytes).
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// The keys whose values are pairs, addressable one element at a time as `KEY.0` and `KEY.1`.
pub const PAIR_KEYS: &[&str] = &[
    "palm.max_accel",
    "start.state",
    "goal.theta_dot",
    "grid.theta",
    "grid.theta_dot",
    "grid.size",
];

impl Scenario {
    /// The margins [`Scenario::with_recommended_margins`] sets: 7% of μ, 1% of the palm's
    /// bounds, a normal force of 5% of the block's weight, and a speed margin of 0.5 rad/s.
    pub const RECOMMENDED_FRICTION_MARGIN: f64 = 0.07;
    /// See [`Scenario::RECOMMENDED_FRICTION_MARGIN`].
    pub const RECOMMENDED_PALM_MARGIN: f64 = 0.01;
    /// See [`Scenario::RECOMMENDED_FRICTION_MARGIN`]: the normal force as a fraction of m·g.
    pub const RECOMMENDED_NORMAL_FRACTION: f64 = 0.05;
    /// See [`Scenario::RECOMMENDED_FRICTION_MARGIN`]: the speed margin, rad/s.
    pub const RECOMMENDED_SPEED_MARGIN: f64 = 0.5;

    /// A copy with the recommended margins: what a robot should run (`phasedp execute` plans
    /// with them when the scenario sets none).
    pub fn with_recommended_margins(&self) -> Scenario {
        let mut s = self.clone();
        s.margin = Margin {
            friction: Self::RECOMMENDED_FRICTION_MARGIN,
            normal_force: Self::RECOMMENDED_NORMAL_FRACTION * s.block.mass * s.world.gravity,
            palm_accel: Self::RECOMMENDED_PALM_MARGIN,
            speed: Self::RECOMMENDED_SPEED_MARGIN,
        };
        s
    }

    /// What a robot should run: this scenario where it sets any margin, else a copy with the
    /// recommended ones (the rule of `phasedp execute` and the page's simulation).
    pub fn for_robot(&self) -> Scenario {
        if self.margin.is_none() {
            self.with_recommended_margins()
        } else {
            self.clone()
        }
    }

    /// A copy without margins: the physical limit.
    pub fn without_margins(&self) -> Scenario {
        Scenario {
            margin: Margin::NONE,
            ..self.clone()
        }
    }

    /// The canonical scenario with a TOML file (if any) and `--set` overrides applied, validated.
    pub fn load(config: Option<&Path>, overrides: &[String]) -> Result<Scenario> {
        let mut scenario = Scenario::default();
        if let Some(path) = config {
            let text = read_bounded(path)?;
            scenario.apply_toml(&text, &path.display().to_string())?;
        }
        for assignment in overrides {
            scenario.apply_override(assignment)?;
        }
        scenario.validate()?;
        Ok(scenario)
    }

    /// Applies every key of a TOML document (unvalidated; call [`Scenario::validate`] after).
    pub fn apply_toml(&mut self, text: &str, source_name: &str) -> Result<()> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let at = e.span().map_or(String::new(), |span| {
                let before = &text[..span.start.min(text.len())];
                let line = before.matches('\n').count() + 1;
                let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
                format!("line {line}, column {column}: ")
            });
            Error::Toml {
                source_name: source_name.to_string(),
                message: format!("{at}{}", one_line(e.message())),
            }
        })?;
        self.apply_table("", &table)
    }

    fn apply_table(&mut self, prefix: &str, table: &toml::Table) -> Result<()> {
        for (name, value) in table {
            let key = if prefix.is_empty() {
                name.clone()
            } else {
                format!("{prefix}.{name}")
            };
            match value {
                toml::Value::Table(inner) if !KEYS.contains(&key.as_str()) => {
                    self.apply_table(&key, inner)?
                }
                _ => self.set(&key, value)?,
            }
        }
        Ok(())
    }

    /// Applies one `KEY=VALUE` override; VALUE is TOML (`1.3`, `[2048, 2048]`).
    pub fn apply_override(&mut self, assignment: &str) -> Result<()> {
        let Some((key, text)) = assignment.split_once('=') else {
            return Err(Error::InvalidOption {
                option: "set".into(),
                value: format!("`{assignment}`"),
                allowed: "write KEY=VALUE, e.g. contact.friction=1.3".into(),
            });
        };
        let key = key.trim();
        let value = parse_value(text.trim()).ok_or_else(|| {
            Error::invalid(
                key,
                format!("`{}`", text.trim()),
                "the value must be a number or an array of numbers, e.g. 1.3 or [2048, 2048]",
            )
        })?;
        self.set(key, &value)
    }

    /// Sets one dotted key from a TOML value, checking only its type (ranges: [`Scenario::validate`]).
    pub fn set(&mut self, key: &str, value: &toml::Value) -> Result<()> {
        if let Some((base, index)) = element_key(key) {
            return self.set_element(key, base, index, value);
        }
        match key {
            "block.length" => self.block.length = float(key, value)?,
            "block.width" => self.block.width = float(key, value)?,
            "block.mass" => self.block.mass = float(key, value)?,
            "contact.friction" => self.contact.friction = float(key, value)?,
            "palm.max_accel" => self.palm.max_accel = float_pair(key, value)?,
            "world.gravity" => self.world.gravity = float(key, value)?,
            "start.state" => self.start.state = float_pair(key, value)?,
            "goal.theta_min" => self.goal.theta_min = float(key, value)?,
            "goal.theta_dot" => self.goal.theta_dot = float_pair(key, value)?,
            "grid.theta" => self.grid.theta = float_pair(key, value)?,
            "grid.theta_dot" => self.grid.theta_dot = float_pair(key, value)?,
            "grid.size" => self.grid.size = count_pair(key, value)?,
            "dp.controls" => self.dp.controls = count(key, value, CONTROLS_RULE)?,
            "margin.friction" => self.margin.friction = float(key, value)?,
            "margin.normal_force" => self.margin.normal_force = float(key, value)?,
            "margin.palm_accel" => self.margin.palm_accel = float(key, value)?,
            "margin.speed" => self.margin.speed = float(key, value)?,
            _ => {
                return Err(Error::UnknownKey {
                    key: key.to_string(),
                    known: KEYS.join(", "),
                })
            }
        }
        Ok(())
    }

    /// Sets one element of a pair key (`palm.max_accel.0` is a1).
    fn set_element(
        &mut self,
        key: &str,
        base: &str,
        index: usize,
        value: &toml::Value,
    ) -> Result<()> {
        if base == "grid.size" {
            let mut size = self.grid.size;
            size[index] = count(key, value, SIZE_RULE)?;
            self.grid.size = size;
            return Ok(());
        }
        let mut pair = match base {
            "palm.max_accel" => self.palm.max_accel,
            "start.state" => self.start.state,
            "goal.theta_dot" => self.goal.theta_dot,
            "grid.theta" => self.grid.theta,
            _ => self.grid.theta_dot,
        };
        pair[index] = float(key, value)?;
        let array = toml::Value::Array(pair.iter().map(|&x| toml::Value::Float(x)).collect());
        self.set(base, &array)
    }

    /// Whether a key takes whole numbers (`dp.controls`, `grid.size.0`, `grid.size.1`).
    pub fn is_count_key(key: &str) -> bool {
        matches!(key, "dp.controls" | "grid.size.0" | "grid.size.1")
    }

    /// Sets a number by dotted key; `KEY.0` / `KEY.1` address one element of a pair
    /// (`palm.max_accel.0` is a1), and a whole number sets a count key. For sweeps.
    pub fn set_number(&mut self, key: &str, value: f64) -> Result<()> {
        let whole = Scenario::is_count_key(key) && value.fract() == 0.0 && value.abs() < 9e15;
        let value = if whole {
            toml::Value::Integer(value as i64)
        } else {
            toml::Value::Float(value)
        };
        self.set(key, &value)
    }

    /// Checks every range rule; the first violation is returned, naming its key.
    pub fn validate(&self) -> Result<()> {
        positive("block.length", self.block.length)?;
        positive("block.width", self.block.width)?;
        positive("block.mass", self.block.mass)?;
        positive("contact.friction", self.contact.friction)?;
        for a in self.palm.max_accel {
            if !(a.is_finite() && a > 0.0) {
                return Err(Error::invalid(
                    "palm.max_accel",
                    fmt_pair(self.palm.max_accel),
                    "both bounds must be positive and finite (m/s²)",
                ));
            }
        }
        positive("world.gravity", self.world.gravity)?;

        ordered("grid.theta", self.grid.theta, "rad")?;
        ordered("grid.theta_dot", self.grid.theta_dot, "rad/s")?;
        for n in self.grid.size {
            if !(2..=MAX_AXIS_NODES).contains(&n) {
                return Err(Error::invalid(
                    "grid.size",
                    format!("[{}, {}]", self.grid.size[0], self.grid.size[1]),
                    format!("{SIZE_RULE}, e.g. [1024, 1024]"),
                ));
            }
        }
        if !(2..=MAX_CONTROLS).contains(&self.dp.controls) {
            return Err(Error::invalid(
                "dp.controls",
                self.dp.controls,
                CONTROLS_RULE,
            ));
        }

        for (key, m) in [
            ("margin.friction", self.margin.friction),
            ("margin.palm_accel", self.margin.palm_accel),
        ] {
            if !(m.is_finite() && (0.0..1.0).contains(&m)) {
                return Err(Error::invalid(
                    key,
                    m,
                    "must be a fraction from 0 (no margin) up to, not including, 1",
                ));
            }
        }
        let n = self.margin.normal_force;
        let weight = self.block.mass * self.world.gravity;
        if !(n.is_finite() && n >= 0.0 && n < weight) {
            return Err(Error::invalid(
                "margin.normal_force",
                n,
                format!("must be a force in N from 0 up to, not including, the block's weight m·g = {weight:.6} N"),
            ));
        }

        let speed = self.margin.speed;
        let top = self.grid.theta_dot[0]
            .abs()
            .max(self.grid.theta_dot[1].abs());
        if !(speed.is_finite() && speed >= 0.0 && speed < top) {
            return Err(Error::invalid(
                "margin.speed",
                speed,
                format!("must be a speed in rad/s from 0 up to, not including, the grid's largest |θ̇| = {top} rad/s"),
            ));
        }

        let [t0, t1] = self.grid.theta;
        let [d0, d1] = self.grid.theta_dot;
        let [s_theta, s_theta_dot] = self.start.state;
        let inside = |x: f64, lo: f64, hi: f64| x.is_finite() && x >= lo && x <= hi;
        if !(inside(s_theta, t0, t1) && inside(s_theta_dot, d0, d1)) {
            return Err(Error::invalid(
                "start.state",
                fmt_pair(self.start.state),
                format!("the start must lie inside the grid, θ in [{t0}, {t1}] rad and θ̇ in [{d0}, {d1}] rad/s"),
            ));
        }
        let g = self.goal.theta_min;
        if !(g.is_finite() && g >= t0 && g <= t1) {
            return Err(Error::invalid(
                "goal.theta_min",
                g,
                format!("the goal must lie inside the grid, θ in [{t0}, {t1}] rad"),
            ));
        }
        let [g0, g1] = self.goal.theta_dot;
        if !(g0.is_finite() && g1.is_finite() && g0 <= g1 && g0 >= d0 && g1 <= d1) {
            return Err(Error::invalid(
                "goal.theta_dot",
                fmt_pair(self.goal.theta_dot),
                format!("must be an ordered pair [low, high] inside the grid's θ̇ range [{d0}, {d1}] rad/s"),
            ));
        }
        Ok(())
    }
}

/// The rule for `grid.size` (2 to [`MAX_AXIS_NODES`]).
const SIZE_RULE: &str = "each size must be a whole number of nodes from 2 to 1048576";

/// The rule for `dp.controls` (2 to [`MAX_CONTROLS`]).
const CONTROLS_RULE: &str = "must be a whole number from 2 to 1000 (at least the two ends L and U)";

/// `KEY.0` / `KEY.1` of a pair key: the pair and the element.
fn element_key(key: &str) -> Option<(&str, usize)> {
    let (base, index) = key.rsplit_once('.')?;
    let index = match index {
        "0" => 0,
        "1" => 1,
        _ => return None,
    };
    PAIR_KEYS.contains(&base).then_some((base, index))
}

/// Reads a scenario file of at most [`MAX_FILE_BYTES`].
fn read_bounded(path: &Path) -> Result<String> {
    use crate::input::Refusal;
    let bytes = crate::input::read_bounded(path, MAX_FILE_BYTES).map_err(|r| match r {
        Refusal::Io(source) => Error::ScenarioFile {
            path: path.to_path_buf(),
            source,
        },
        r => Error::option(
            "config",
            path.display(),
            format!(
                "must be a scenario file of at most {MAX_FILE_BYTES} bytes of TOML: it {}",
                r.words()
            ),
        ),
    })?;
    String::from_utf8(bytes).map_err(|_| {
        Error::option(
            "config",
            path.display(),
            "a scenario file must be UTF-8 text (TOML)",
        )
    })
}

/// Parses the right-hand side of `--set` as a TOML value; a number TOML does not spell (`NaN`,
/// `Infinity`, `1e400`) is read as the f64 it means, so range checks name it.
fn parse_value(text: &str) -> Option<toml::Value> {
    let doc: Option<toml::Table> = format!("v = {text}").parse().ok();
    doc.and_then(|d| d.get("v").cloned())
        .or_else(|| text.parse::<f64>().ok().map(toml::Value::Float))
}

fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn float(key: &str, value: &toml::Value) -> Result<f64> {
    match value {
        toml::Value::Float(x) => Ok(*x),
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(Error::invalid(key, other, "must be a number")),
    }
}

fn float_pair(key: &str, value: &toml::Value) -> Result<[f64; 2]> {
    let wrong = || {
        Error::invalid(
            key,
            value,
            "must be an array of two numbers, e.g. [0.0, 1.0]",
        )
    };
    let toml::Value::Array(items) = value else {
        return Err(wrong());
    };
    match items.as_slice() {
        [a, b] => Ok([
            float(key, a).map_err(|_| wrong())?,
            float(key, b).map_err(|_| wrong())?,
        ]),
        _ => Err(wrong()),
    }
}

/// A whole number >= 0 (its range is checked by [`Scenario::validate`], with `rule`, the same
/// sentence as here).
fn count(key: &str, value: &toml::Value, rule: &str) -> Result<usize> {
    match value {
        toml::Value::Integer(i) if *i >= 0 => Ok(*i as usize),
        other => Err(Error::invalid(key, other, rule)),
    }
}

fn count_pair(key: &str, value: &toml::Value) -> Result<[usize; 2]> {
    let wrong = || {
        Error::invalid(
            key,
            value,
            format!("must be an array of two whole numbers: {SIZE_RULE}, e.g. [1024, 1024]"),
        )
    };
    let toml::Value::Array(items) = value else {
        return Err(wrong());
    };
    match items.as_slice() {
        [a, b] => Ok([
            count(key, a, SIZE_RULE).map_err(|_| wrong())?,
            count(key, b, SIZE_RULE).map_err(|_| wrong())?,
        ]),
        _ => Err(wrong()),
    }
}

fn positive(key: &str, x: f64) -> Result<()> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(key, x, "must be positive and finite"))
    }
}

fn ordered(key: &str, pair: [f64; 2], unit: &str) -> Result<()> {
    if pair[0].is_finite() && pair[1].is_finite() && pair[0] < pair[1] {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            fmt_pair(pair),
            format!("must be an ordered range [min, max] of finite values ({unit}) with min < max"),
        ))
    }
}

fn fmt_pair(p: [f64; 2]) -> String {
    format!("[{}, {}]", p[0], p[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canonical_defaults_validate() {
        Scenario::default().validate().unwrap();
    }

    #[test]
    fn file_and_overrides_apply_in_order() {
        let mut s = Scenario::default();
        s.apply_toml(
            "[contact]\nfriction = 1.3\n[grid]\nsize = [65, 33]\n",
            "test",
        )
        .unwrap();
        s.apply_override("contact.friction=1.25").unwrap();
        s.apply_override("palm.max_accel=[10, 4.5]").unwrap();
        assert_eq!(s.contact.friction, 1.25);
        assert_eq!(s.grid.size, [65, 33]);
        assert_eq!(s.palm.max_accel, [10.0, 4.5]);
        s.validate().unwrap();
    }

    #[test]
    fn unknown_keys_are_named() {
        let mut s = Scenario::default();
        let e = s.apply_toml("[contact]\nfrction = 1.3\n", "f").unwrap_err();
        assert!(e.to_string().contains("contact.frction"), "{e}");
        let e = s.apply_override("blok.length=0.1").unwrap_err();
        assert!(e.to_string().contains("blok.length"), "{e}");
    }

    #[test]
    fn range_violations_are_named() {
        for (set, key) in [
            ("block.length=-0.1", "block.length"),
            ("contact.friction=0", "contact.friction"),
            ("palm.max_accel=[15, nan]", "palm.max_accel"),
            ("world.gravity=inf", "world.gravity"),
            ("grid.theta=[1, 0]", "grid.theta"),
            ("grid.size=[1, 64]", "grid.size"),
            ("goal.theta_min=2.0", "goal.theta_min"),
            ("goal.theta_dot=[-30, 1]", "goal.theta_dot"),
            ("start.state=[0, 25]", "start.state"),
            ("dp.controls=1", "dp.controls"),
        ] {
            let mut s = Scenario::default();
            s.apply_override(set).unwrap();
            let e = s.validate().unwrap_err();
            assert!(e.is_invalid_input());
            assert!(e.to_string().contains(key), "{set}: {e}");
        }
    }

    #[test]
    fn wrong_types_are_named() {
        let mut s = Scenario::default();
        let e = s.apply_override("grid.size=[1024]").unwrap_err();
        assert!(e.to_string().contains("grid.size"), "{e}");
        let e = s.apply_override("contact.friction=abc").unwrap_err();
        assert!(e.to_string().contains("contact.friction"), "{e}");
    }
}
