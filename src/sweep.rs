//! Parameter sweeps: one or two scenario keys over ranges, a solve per point, a table.

use crate::backend::Backend;
use crate::dp::{Problem, SolveOptions};
use crate::error::{Error, Result};
use crate::grid::Grid;
use crate::model::TippingModel;
use crate::reach::SetArea;
use crate::scenario::Scenario;
use std::time::Instant;

/// One swept key: `count` values evenly from `start` to `stop` inclusive.
#[derive(Clone, Debug, PartialEq)]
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
        let bad = |why: &str| Error::InvalidOption {
            option: "--vary".into(),
            value: format!("`{text}`"),
            allowed: format!(
                "{why}; write KEY=START:STOP:COUNT, e.g. --vary contact.friction=1.2:2.0:17"
            ),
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
            .filter(|&c| c >= 1)
            .ok_or_else(|| bad("COUNT must be a whole number >= 1"))?;
        let vary = Vary {
            key: key.trim().to_string(),
            start,
            stop,
            count,
        };
        // The key must name a number of the scenario.
        Scenario::default().set_number(&vary.key, start)?;
        Ok(vary)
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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` with 0 <= I < N.
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || Error::InvalidOption {
            option: "--shard".into(),
            value: format!("`{text}`"),
            allowed: "write I/N with whole numbers 0 <= I < N, e.g. --shard 0/4".into(),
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
}

/// Every point of the sweep: (index, one value per key), the first key varying fastest.
pub fn points(varies: &[Vary]) -> Vec<(usize, Vec<f64>)> {
    let total: usize = varies.iter().map(|v| v.count).product();
    (0..total)
        .map(|index| {
            let mut rest = index;
            let values = varies
                .iter()
                .map(|v| {
                    let k = rest % v.count;
                    rest /= v.count;
                    v.value(k)
                })
                .collect();
            (index, values)
        })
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
) -> Result<SweepPoint> {
    let t = Instant::now();
    let mut s = base.clone();
    for (v, &x) in varies.iter().zip(values) {
        s.set_number(&v.key, x)?;
    }
    s.validate()?;
    let model = TippingModel::new(&s);
    let grid = Grid::new(&s);
    let field = backend.cone_field(&model, &grid)?;
    let (mut problem, feasible) = Problem::tipping_owned(&s, &model, field)?;
    problem.dp.dt = options.dt.unwrap_or(0.0);
    let [a, b] = s.start.state;
    let cell = grid.theta.step() * grid.theta_dot.step();
    let feasible_nodes = feasible.iter().filter(|&&f| f == 1).count().max(1);
    let area = |values: &[f32]| {
        let nodes = values.iter().filter(|v| v.is_finite()).count();
        SetArea {
            nodes,
            area: nodes as f64 * cell,
            fraction_of_feasible: nodes as f64 / feasible_nodes as f64,
        }
    };
    let go = backend.solve(&problem, options, |_, _| {})?;
    let start_feasible = model.bounds(a, b).is_some();
    let start_cost = if start_feasible {
        crate::rollout::choice(&problem, &go, a as f32, b as f32)
            .map(|c| c.cost as f64)
            .filter(|c| c.is_finite())
    } else {
        None
    };
    let backward = area(&go.value);
    // Time-to-come wherever the start is feasible, whether or not the goal can be reached.
    let forward = if start_feasible {
        let come = backend.solve(&problem.time_to_come(s.start.state)?, options, |_, _| {})?;
        area(&come.value)
    } else {
        SetArea {
            nodes: 0,
            area: 0.0,
            fraction_of_feasible: 0.0,
        }
    };
    Ok(SweepPoint {
        index,
        values: values.to_vec(),
        feasible_from_rest: start_cost.is_some(),
        start_cost_s: start_cost,
        bang_bang_s: crate::bang_bang::optimum(&s).map(|b| b.time),
        backward_area: backward.area,
        forward_area: forward.area,
        backward_fraction: backward.fraction_of_feasible,
        forward_fraction: forward.fraction_of_feasible,
        wall_s: t.elapsed().as_secs_f64(),
    })
}

/// The CSV header for `keys`.
pub fn csv_header(keys: &[String]) -> String {
    let mut cols = vec!["point".to_string()];
    cols.extend(keys.iter().cloned());
    cols.extend(
        [
            "feasible_from_rest",
            "start_cost_s",
            "bang_bang_s",
            "backward_area",
            "forward_area",
            "backward_fraction",
            "forward_fraction",
            "wall_s",
        ]
        .map(String::from),
    );
    cols.join(",")
}

/// One CSV row (empty fields for absent values).
pub fn csv_row(p: &SweepPoint) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
    let mut cols = vec![p.index.to_string()];
    cols.extend(p.values.iter().map(|v| v.to_string()));
    cols.extend([
        (p.feasible_from_rest as u8).to_string(),
        opt(p.start_cost_s),
        opt(p.bang_bang_s),
        p.backward_area.to_string(),
        p.forward_area.to_string(),
        p.backward_fraction.to_string(),
        p.forward_fraction.to_string(),
        p.wall_s.to_string(),
    ]);
    cols.join(",")
}

/// Reads a sweep.csv: the keys and the points.
pub fn read_csv(text: &str, source: &str) -> Result<(Vec<String>, Vec<SweepPoint>)> {
    let bad = |line: usize, why: &str| Error::InvalidOption {
        option: "--merge".into(),
        value: format!("{source} line {line}"),
        allowed: format!("{why}: expected a sweep.csv written by phasedp sweep"),
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| bad(1, "the file is empty"))?
        .split(',')
        .collect();
    let fixed = 8;
    if header.len() < fixed + 2 || header[0] != "point" {
        return Err(bad(1, "the header is not a sweep header"));
    }
    let keys: Vec<String> = header[1..header.len() - fixed]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut points = Vec::new();
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            return Err(bad(n + 2, "wrong number of fields"));
        }
        let num = |s: &str| s.parse::<f64>().map_err(|_| bad(n + 2, "not a number"));
        let opt = |s: &str| {
            if s.is_empty() {
                Ok(None)
            } else {
                num(s).map(Some)
            }
        };
        let k = keys.len();
        points.push(SweepPoint {
            index: f[0].parse().map_err(|_| bad(n + 2, "bad point index"))?,
            values: f[1..1 + k].iter().map(|s| num(s)).collect::<Result<_>>()?,
            feasible_from_rest: f[1 + k] == "1",
            start_cost_s: opt(f[2 + k])?,
            bang_bang_s: opt(f[3 + k])?,
            backward_area: num(f[4 + k])?,
            forward_area: num(f[5 + k])?,
            backward_fraction: num(f[6 + k])?,
            forward_fraction: num(f[7 + k])?,
            wall_s: num(f[8 + k])?,
        });
    }
    Ok((keys, points))
}
