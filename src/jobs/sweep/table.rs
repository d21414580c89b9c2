//! Parameter sweeps: one or two scenario keys over ranges, a solve per point, a table.

use crate::error::{Error, Result};
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use crate::solver::backend::Backend;
use crate::solver::dp::{Problem, Solution, SolveOptions};
use crate::solver::grid::Grid;
use crate::solver::reach::SetArea;
use std::time::Instant;

/// The most points one sweep may have (every shard together).
pub const MAX_POINTS: usize = 1_000_000;

/// One swept key: `count` values evenly from `start` to `stop` inclusive.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Vary {
    /// Dotted scenario key (`contact.friction`, `palm.max_accel.0`).
    pub key: String,
    /// First value.
    pub start: f64,
    /// Last value.
    pub stop: f64,
    /// Number of values (>= 1).
    pub count: usize,
}

impl Vary {
    /// Parses `KEY=START:STOP:COUNT`, checking the key against the scenario.
    pub fn parse(text: &str) -> Result<Vary> {
        let bad = |why: &str| {
            Error::option(
                "vary",
                format!("`{text}`"),
                format!("{why}; write KEY=START:STOP:COUNT, e.g. contact.friction=1.2:2.0:17"),
            )
        };
        let (key, range) = text.split_once('=').ok_or_else(|| bad("there is no `=`"))?;
        let parts: Vec<&str> = range.split(':').collect();
        let [a, b, n] = parts.as_slice() else {
            return Err(bad("the range needs three fields"));
        };
        let number = |s: &str| s.trim().parse::<f64>().ok().filter(|x| x.is_finite());
        let (Some(start), Some(stop)) = (number(a), number(b)) else {
            return Err(bad("START and STOP must be finite numbers"));
        };
        let count = n
            .trim()
            .parse::<usize>()
            .ok()
            .filter(|&c| (1..=MAX_POINTS).contains(&c))
            .ok_or_else(|| {
                bad(&format!(
                    "COUNT must be a whole number from 1 to {MAX_POINTS}"
                ))
            })?;
        let vary = Vary {
            key: key.trim().to_string(),
            start,
            stop,
            count,
        };
        vary.check()?;
        Ok(vary)
    }

    /// Checks the key names a number of the scenario and that every value can be set there
    /// (a whole number for `dp.controls`); ranges are checked per point by the scenario.
    pub fn check(&self) -> Result<()> {
        if !(1..=MAX_POINTS).contains(&self.count) {
            return Err(Error::option(
                "vary",
                format!("{} with COUNT {}", self.key, self.count),
                format!("COUNT must be a whole number from 1 to {MAX_POINTS}"),
            ));
        }
        let mut s = Scenario::default();
        for k in [0, self.count / 2, self.count - 1] {
            s.set_number(&self.key, self.value(k))?;
        }
        if Scenario::is_count_key(&self.key) {
            if let Some(k) = (0..self.count).find(|&k| self.value(k).fract() != 0.0) {
                return Err(Error::option(
                    "vary",
                    format!("{}={}:{}:{}", self.key, self.start, self.stop, self.count),
                    format!(
                        "{} takes whole numbers, and value {k} of the range is {}; choose START, STOP and COUNT so that every step is whole",
                        self.key,
                        self.value(k)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Value `k`.
    pub fn value(&self, k: usize) -> f64 {
        if self.count == 1 {
            self.start
        } else {
            self.start + (self.stop - self.start) * k as f64 / (self.count - 1) as f64
        }
    }
}

/// `I/N`: run the points whose index is I modulo N.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` with 0 <= I < N.
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || {
            Error::option(
                "shard",
                format!("`{text}`"),
                "write I/N with whole numbers 0 <= I < N, e.g. 0/4",
            )
        };
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (i, n) = (
            i.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        if n == 0 || i >= n {
            return Err(bad());
        }
        Ok(Shard { index: i, count: n })
    }

    /// The indices of the points of a `total`-point sweep that this shard runs.
    pub fn indices(&self, total: usize) -> impl Iterator<Item = usize> {
        (self.index..total).step_by(self.count)
    }
}

/// The sweep's keys, checked together: one or two, no key twice, at most [`MAX_POINTS`]
/// points in all. Returns the number of points.
pub fn check_varies(varies: &[Vary]) -> Result<usize> {
    if varies.is_empty() || varies.len() > 2 {
        return Err(Error::option(
            "vary",
            format!("given {} times", varies.len()),
            "give one or two KEY=START:STOP:COUNT to vary (or shard directories to merge)",
        ));
    }
    for v in varies {
        v.check()?;
    }
    if varies.len() == 2 {
        let base = |k: &str| {
            k.strip_suffix(".0")
                .or(k.strip_suffix(".1"))
                .map(str::to_string)
        };
        let (a, b) = (&varies[0].key, &varies[1].key);
        let overlap = a == b
            || base(a).as_deref() == Some(b.as_str())
            || base(b).as_deref() == Some(a.as_str());
        if overlap {
            return Err(Error::option(
                "vary",
                b,
                format!("is swept twice (with `{a}`): sweep two different keys"),
            ));
        }
    }
    let total = varies
        .iter()
        .try_fold(1usize, |n, v| n.checked_mul(v.count))
        .filter(|&n| n <= MAX_POINTS);
    total.ok_or_else(|| {
        Error::option(
            "vary",
            varies
                .iter()
                .map(|v| format!("{} ({} values)", v.key, v.count))
                .collect::<Vec<_>>()
                .join(" × "),
            format!("a sweep has at most {MAX_POINTS} points in all"),
        )
    })
}

/// The values of point `index` (one per key, the first key varying fastest).
pub fn point(varies: &[Vary], index: usize) -> Vec<f64> {
    let mut rest = index;
    varies
        .iter()
        .map(|v| {
            let k = rest % v.count;
            rest /= v.count;
            v.value(k)
        })
        .collect()
}

/// Every point of the sweep: (index, one value per key), the first key varying fastest.
/// Check the count first ([`check_varies`]): this holds them all.
pub fn points(varies: &[Vary]) -> Vec<(usize, Vec<f64>)> {
    let total: usize = varies.iter().map(|v| v.count).product();
    (0..total)
        .map(|index| (index, point(varies, index)))
        .collect()
}

/// What one sweep point found.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPoint {
    /// Index in the whole sweep.
    pub index: usize,
    /// The swept keys' values.
    pub values: Vec<f64>,
    /// Whether the goal can be reached from the start (V(start) finite).
    pub feasible_from_rest: bool,
    /// The DP's V(start), s.
    pub start_cost_s: Option<f64>,
    /// The exact one-switch bang-bang optimum, s, where it applies.
    pub bang_bang_s: Option<f64>,
    /// Area of the backward reachable set, rad²/s.
    pub backward_area: f64,
    /// Area of the forward reachable set, rad²/s.
    pub forward_area: f64,
    /// Backward reachable fraction of the feasible area.
    pub backward_fraction: f64,
    /// Forward reachable fraction of the feasible area.
    pub forward_fraction: f64,
    /// Wall time of the point, s.
    pub wall_s: f64,
}

/// Solves one point: the scenario with the values set, validated.
pub fn run_point(
    backend: &Backend,
    base: &Scenario,
    varies: &[Vary],
    index: usize,
    values: &[f64],
    options: &SolveOptions,
    progress: &dyn crate::progress::Progress,
) -> Result<SweepPoint> {
    let t = Instant::now();
    let point = PointProblems::new(backend, base, varies, index, values, options)?;
    let go = backend.solve_with(&point.problem, options, progress)?;
    let come = match &point.come {
        Some(come) => Some(backend.solve_with(come, options, progress)?),
        None => None,
    };
    Ok(point.finish(&go, come.as_ref(), t.elapsed().as_secs_f64()))
}

/// A sweep point's problems, before they are solved: its time-to-go problem and, wherever the
/// start is feasible, its time-to-come problem (whether or not the goal can be reached).
pub struct PointProblems {
    index: usize,
    values: Vec<f64>,
    scenario: Scenario,
    /// The time-to-go problem.
    pub problem: Problem,
    /// The time-to-come problem, where the start is feasible.
    pub come: Option<Problem>,
    feasible_nodes: usize,
}

impl PointProblems {
    /// The point's scenario (the values set, validated), its cone field and problems.
    pub fn new(
        backend: &Backend,
        base: &Scenario,
        varies: &[Vary],
        index: usize,
        values: &[f64],
        options: &SolveOptions,
    ) -> Result<PointProblems> {
        let mut s = base.clone();
        for (v, &x) in varies.iter().zip(values) {
            s.set_number(&v.key, x)?;
        }
        s.validate()?;
        let model = TippingModel::new(&s);
        let grid = Grid::new(&s);
        let field = backend.cone_field(&model, &grid)?;
        let (mut problem, feasible) = Problem::tipping_owned(&s, &model, field)?;
        problem.dp.dt = options
            .dt
            .unwrap_or_else(|| crate::solver::dp::default_dt(&grid, Some(s.goal.theta_dot)));
        let [a, b] = s.start.state;
        let come = match model.bounds(a, b) {
            Some(_) => Some(problem.time_to_come(s.start.state)?),
            None => None,
        };
        Ok(PointProblems {
            index,
            values: values.to_vec(),
            feasible_nodes: feasible.iter().filter(|&&f| f == 1).count().max(1),
            scenario: s,
            problem,
            come,
        })
    }

    /// The point's row from its solutions (`come` where there is a time-to-come problem).
    pub fn finish(&self, go: &Solution, come: Option<&Solution>, wall_s: f64) -> SweepPoint {
        let grid = &self.problem.grid;
        let cell = grid.theta.step() * grid.theta_dot.step();
        let area = |values: &[f32]| {
            let nodes = values.iter().filter(|v| v.is_finite()).count();
            SetArea {
                nodes,
                area: nodes as f64 * cell,
                fraction_of_feasible: nodes as f64 / self.feasible_nodes as f64,
            }
        };
        let start_cost = match self.come {
            Some(_) => {
                crate::model::tipping::problem::start_cost(&self.problem, go, &self.scenario)
            }
            None => None,
        };
        let backward = area(&go.value);
        let forward = come.map_or(
            SetArea {
                nodes: 0,
                area: 0.0,
                fraction_of_feasible: 0.0,
            },
            |c| area(&c.value),
        );
        SweepPoint {
            index: self.index,
            values: self.values.clone(),
            feasible_from_rest: start_cost.is_some(),
            start_cost_s: start_cost,
            bang_bang_s: crate::model::tipping::bang_bang::optimum(&self.scenario).map(|b| b.time),
            backward_area: backward.area,
            forward_area: forward.area,
            backward_fraction: backward.fraction_of_feasible,
            forward_fraction: forward.fraction_of_feasible,
            wall_s,
        }
    }
}

/// The fixed columns of sweep.csv after the point index and the keys.
pub const COLUMNS: [&str; 8] = [
    "feasible_from_rest",
    "start_cost_s",
    "bang_bang_s",
    "backward_area",
    "forward_area",
    "backward_fraction",
    "forward_fraction",
    "wall_s",
];

/// The CSV header for `keys`.
pub fn header(keys: &[String]) -> Vec<String> {
    let mut cols = vec!["point".to_string()];
    cols.extend(keys.iter().cloned());
    cols.extend(COLUMNS.map(String::from));
    cols
}

/// The CSV header for `keys`, as one line.
pub fn csv_header(keys: &[String]) -> String {
    header(keys).join(",")
}

/// One value of a sweep's table, typed: what the CSV writes as text and Python as an array.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Cell {
    /// A whole number (`point`).
    Int(i64),
    /// A flag (`feasible_from_rest`: 0 or 1 in the CSV).
    Flag(bool),
    /// A number, absent where it does not apply (an empty field, NaN in an array).
    Number(Option<f64>),
}

impl Cell {
    /// The CSV field.
    pub fn text(&self) -> String {
        match *self {
            Cell::Int(k) => k.to_string(),
            Cell::Flag(f) => (f as u8).to_string(),
            Cell::Number(x) => x.map_or(String::new(), |v| v.to_string()),
        }
    }
}

/// A point's row, in [`header`]'s order: the point, the swept keys' values, then [`COLUMNS`].
pub fn cells(p: &SweepPoint) -> Vec<Cell> {
    let mut cols = vec![Cell::Int(p.index as i64)];
    cols.extend(p.values.iter().map(|&v| Cell::Number(Some(v))));
    cols.extend([
        Cell::Flag(p.feasible_from_rest),
        Cell::Number(p.start_cost_s),
        Cell::Number(p.bang_bang_s),
        Cell::Number(Some(p.backward_area)),
        Cell::Number(Some(p.forward_area)),
        Cell::Number(Some(p.backward_fraction)),
        Cell::Number(Some(p.forward_fraction)),
        Cell::Number(Some(p.wall_s)),
    ]);
    cols
}

/// One CSV record (empty fields for absent values).
pub fn record(p: &SweepPoint) -> Vec<String> {
    cells(p).iter().map(Cell::text).collect()
}

/// One CSV row, as one line.
pub fn csv_row(p: &SweepPoint) -> String {
    record(p).join(",")
}

/// Reads a sweep.csv (quoted fields and extra columns such as a pandas index are fine: columns
/// are found by name): the keys and the points.
pub fn read_csv(text: &str, source: &str) -> Result<(Vec<String>, Vec<SweepPoint>)> {
    let bad = |line: u64, why: &str| {
        Error::option(
            "merge",
            format!("{source} line {line}"),
            format!("{why}: expected a sweep.csv written by phasedp sweep"),
        )
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(|_| bad(1, "the header cannot be read"))?
        .iter()
        .map(String::from)
        .collect();
    let col = |name: &str| header.iter().position(|h| h == name);
    let (Some(point_col), Some(first_fixed)) = (col("point"), col(COLUMNS[0])) else {
        return Err(bad(1, "the header is not a sweep header"));
    };
    let fixed: Option<Vec<usize>> = COLUMNS.iter().map(|c| col(c)).collect();
    let Some(fixed) = fixed.filter(|_| first_fixed > point_col + 1) else {
        return Err(bad(1, "the header is not a sweep header"));
    };
    let keys: Vec<String> = header[point_col + 1..first_fixed].to_vec();
    let mut points = Vec::new();
    for (n, record) in reader.records().enumerate() {
        let line = n as u64 + 2;
        let record = record.map_err(|_| bad(line, "wrong number of fields"))?;
        let field = |c: usize| record.get(c).unwrap_or("");
        let num = |c: usize| {
            field(c)
                .parse::<f64>()
                .map_err(|_| bad(line, "not a number"))
        };
        let opt = |c: usize| {
            if field(c).is_empty() {
                Ok(None)
            } else {
                num(c).map(Some)
            }
        };
        points.push(SweepPoint {
            index: field(point_col)
                .parse()
                .map_err(|_| bad(line, "bad point index"))?,
            values: (point_col + 1..first_fixed)
                .map(num)
                .collect::<Result<_>>()?,
            feasible_from_rest: field(fixed[0]) == "1",
            start_cost_s: opt(fixed[1])?,
            bang_bang_s: opt(fixed[2])?,
            backward_area: num(fixed[3])?,
            forward_area: num(fixed[4])?,
            backward_fraction: num(fixed[5])?,
            forward_fraction: num(fixed[6])?,
            wall_s: num(fixed[7])?,
        });
    }
    Ok((keys, points))
}
