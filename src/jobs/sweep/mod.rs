//! The sweep job: one or two scenario keys over ranges, a solve per point, a table; and the
//! merge of the shards of one sweep.

pub mod table;

use super::summary::{to_json, Base, Subject};
use super::{secs, with_total, Saved, Timings};
use crate::error::{Error, Result};
use crate::jobs::sweep::table::{
    check_varies, point, run_point, PointProblems, Shard, SweepPoint, Vary,
};
use crate::model::tipping::scenario::Scenario;
use crate::output::plot::sweep as plot;
use crate::output::Staged;
use crate::progress::Progress;
use crate::solver::backend::{Backend, BackendInfo};
use crate::solver::dp::SolveOptions;
use crate::solver::grid::Grid;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepOptions {
    /// One or two keys and their ranges.
    pub vary: Vec<Vary>,
    /// Run only every N-th point from I.
    pub shard: Option<Shard>,
    /// The solver of every point.
    pub solve: SolveOptions,
}

/// A sweep's table.
#[derive(Clone, Debug)]
pub struct SweepResult {
    /// The base scenario (each point sets the swept keys on it).
    pub scenario: Scenario,
    /// The keys and ranges.
    pub vary: Vec<Vary>,
    /// The shard run, if any.
    pub shard: Option<Shard>,
    /// The solver options, resolved.
    pub options: SolveOptions,
    /// The points, by index.
    pub points: Vec<SweepPoint>,
    /// Why the goal cannot be reached, for each point not feasible from rest: `(index, reason)`.
    pub unreachable: Vec<(usize, String)>,
    /// The backend that ran the points.
    pub backend: BackendInfo,
    /// Wall seconds per phase.
    pub timings: Timings,
}

/// Forwards only cancellation: a sweep reports points, not the passes inside each.
struct PointsOnly<'a>(&'a dyn Progress);

impl Progress for PointsOnly<'_> {
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
}

/// A point's line in the progress display.
fn point_detail(p: &SweepPoint) -> String {
    p.start_cost_s
        .map_or("unreachable".into(), |t| format!("V = {:.2} ms", t * 1e3))
}

/// The most host memory one GPU batch of sweep points holds (the batch is split beyond it).
const GPU_BATCH_HOST_BYTES: u64 = 1 << 30;

/// Host bytes per node of one sweep point in a GPU batch: its two problems' bounds and their
/// two solutions' values and policies.
const GPU_BATCH_BYTES_PER_NODE: u64 = 32;

/// Runs the sweep's points (or its shard's), every point's scenario checked before any is solved.
///
/// Long for a reason: the points side by side on one thread each, their rows written as they
/// finish: one loop whose order is the table's.
pub fn sweep(
    scenario: &Scenario,
    options: &SweepOptions,
    backend: &Backend,
    progress: &dyn Progress,
) -> Result<SweepResult> {
    let _work = crate::solver::gpu::work::begin();
    let t = Instant::now();
    scenario.validate()?;
    let total = check_varies(&options.vary)?;
    let grid = Grid::new(scenario);
    if options.solve.extrapolate {
        return Err(Error::option(
            "extrapolate",
            "in a sweep",
            "applies to solve and reach (a sweep reports each point's grid value)",
        ));
    }
    options
        .solve
        .validate(&grid, Some(scenario.goal.theta_dot))?;
    let shard = options.shard.unwrap_or(Shard { index: 0, count: 1 });
    if shard.index >= total {
        return Err(Error::option(
            "shard",
            format!("{}/{}", shard.index, shard.count),
            format!(
                "selects no point: the sweep has {total} point{}, so a shard index must be below {total}",
                if total == 1 { "" } else { "s" }
            ),
        ));
    }
    let mine: Vec<usize> = shard.indices(total).collect();
    for &index in &mine {
        let mut s = scenario.clone();
        for (v, x) in options.vary.iter().zip(point(&options.vary, index)) {
            s.set_number(&v.key, x)?;
        }
        s.validate()?;
    }
    crate::solver::cone::check_host_memory(
        &grid,
        crate::solver::cone::HOST_BYTES_PER_NODE + 2 * crate::solver::dp::SOLVE_BYTES_PER_NODE,
        "phasedp sweep",
    )?;
    let done = std::sync::atomic::AtomicU64::new(0);
    let quiet = PointsOnly(progress);
    let run = |index: usize, backend: &Backend, solve: &SolveOptions| -> Result<SweepPoint> {
        if progress.cancelled() {
            return Err(Error::Cancelled);
        }
        let values = point(&options.vary, index);
        let p = run_point(
            backend,
            scenario,
            &options.vary,
            index,
            &values,
            solve,
            &quiet,
        )?;
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress.update("point", n, mine.len() as u64, &point_detail(&p));
        Ok(p)
    };
    // On the CPU the points run side by side, one march thread each: the march scales to two
    // threads only ~1.5x, whole points scale fully. On a GPU the marches of a batch of points
    // (time-to-go and time-to-come of each) run together, every dispatch serving all of them;
    // each point's wall_s is then the batch's time shared equally.
    let batched = |b: &Backend| -> Result<Vec<SweepPoint>> {
        let per_batch =
            (GPU_BATCH_HOST_BYTES / (grid.len() as u64 * GPU_BATCH_BYTES_PER_NODE)).max(1) as usize;
        let mut points = Vec::with_capacity(mine.len());
        for batch in mine.chunks(per_batch) {
            if progress.cancelled() {
                return Err(Error::Cancelled);
            }
            let t = Instant::now();
            let prepared = batch
                .iter()
                .map(|&i| {
                    let values = point(&options.vary, i);
                    PointProblems::new(b, scenario, &options.vary, i, &values, &options.solve)
                })
                .collect::<Result<Vec<_>>>()?;
            let problems: Vec<&crate::solver::dp::Problem> = prepared
                .iter()
                .flat_map(|p| std::iter::once(&p.problem).chain(p.come.as_ref()))
                .collect();
            let solutions = b.solve_many(&problems, &options.solve, &quiet)?;
            let wall = secs(t) / batch.len() as f64;
            let mut solved = solutions.iter();
            for p in &prepared {
                let go = solved.next().expect("a time-to-go solution");
                let come = p
                    .come
                    .as_ref()
                    .map(|_| solved.next().expect("a time-to-come solution"));
                let row = p.finish(go, come, wall);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress.update("point", n, mine.len() as u64, &point_detail(&row));
                points.push(row);
            }
        }
        Ok(points)
    };
    let run_all = |b: &Backend| -> Result<Vec<SweepPoint>> {
        match b {
            Backend::Cpu => {
                use rayon::prelude::*;
                let one = SolveOptions {
                    threads: Some(1),
                    ..options.solve
                };
                mine.par_iter().map(|&i| run(i, b, &one)).collect()
            }
            Backend::Gpu(_) if options.solve.method == crate::solver::dp::Method::March => {
                batched(b)
            }
            Backend::Gpu(_) => mine.iter().map(|&i| run(i, b, &options.solve)).collect(),
        }
    };
    let (mut points, ran) = super::on_backend(backend, progress, run_all)?;
    points.sort_by_key(|p| p.index);
    Ok(SweepResult {
        scenario: scenario.clone(),
        vary: options.vary.clone(),
        shard: options.shard,
        options: options.solve,
        unreachable: reasons(scenario, &options.vary, &points)?,
        points,
        backend: ran.info(),
        timings: vec![("points".into(), secs(t))],
    })
}

/// [`crate::model::tipping::plan::unreachable_reason`] for each point not feasible from rest.
fn reasons(base: &Scenario, vary: &[Vary], points: &[SweepPoint]) -> Result<Vec<(usize, String)>> {
    points
        .iter()
        .filter(|p| !p.feasible_from_rest)
        .map(|p| {
            let mut s = base.clone();
            for (v, &x) in vary.iter().zip(&p.values) {
                s.set_number(&v.key, x)?;
            }
            let model = crate::model::TippingModel::new(&s);
            Ok((
                p.index,
                crate::model::tipping::plan::unreachable_reason(&model, &s),
            ))
        })
        .collect()
}

impl SweepResult {
    /// The keys, in order.
    pub fn keys(&self) -> Vec<String> {
        self.vary.iter().map(|v| v.key.clone()).collect()
    }

    /// Points reachable from rest.
    pub fn reachable(&self) -> usize {
        self.points.iter().filter(|p| p.feasible_from_rest).count()
    }

    /// The figure's title.
    pub fn title(&self) -> String {
        format!(
            "Sweep of {}: {} points, {} reachable from rest",
            self.keys().join(" × "),
            self.points.len(),
            self.reachable()
        )
    }

    fn summary_with(&self, timings: &[(String, f64)]) -> Value {
        let grid = Grid::new(&self.scenario);
        let unreachable = self
            .unreachable
            .iter()
            .map(|(k, why)| {
                let point = self.points.iter().find(|p| p.index == *k);
                UnreachableKey {
                    point: *k,
                    values: self
                        .vary
                        .iter()
                        .zip(point.map_or(&[][..], |p| &p.values))
                        .map(|(v, x)| (v.key.as_str(), *x))
                        .collect(),
                    unreachable_reason: why,
                }
            })
            .collect();
        to_json(&SweepSummary {
            base: Base::new(
                "sweep",
                Subject::Scenario(&self.scenario),
                &grid,
                &self.backend,
                timings,
            ),
            keys: self.keys(),
            vary: &self.vary,
            points: self.points.len(),
            reachable_from_rest: self.reachable(),
            unreachable,
            shard: self.shard,
            solve: SweepSolveKey {
                method: self.options.method,
                tolerance_s: self.options.tolerance,
                max_passes: self.options.max_passes,
                dt_s: self.options.dt,
            },
        })
    }

    /// What summary.json holds (the timings of the computation so far).
    pub fn summary(&self) -> Value {
        self.summary_with(&with_total(&self.timings, &[]))
    }

    /// Writes sweep.csv, sweep.png and summary.json into `dir`.
    pub fn save(&self, dir: &Path) -> Result<Saved> {
        let t = Instant::now();
        let keys = self.keys();
        let dots: Vec<plot::SweepPoint> = self
            .points
            .iter()
            .map(|p| plot::SweepPoint {
                values: &p.values,
                feasible_from_rest: p.feasible_from_rest,
                start_cost_s: p.start_cost_s,
                bang_bang_s: p.bang_bang_s,
            })
            .collect();
        let png = plot::render(&keys, &dots, &self.title())?;
        let t_render = secs(t);
        let mut out = Staged::new(dir)?;
        crate::output::write_csv(
            &mut out,
            "sweep.csv",
            &crate::jobs::sweep::table::header(&keys),
            self.points.iter().map(crate::jobs::sweep::table::record),
        )?;
        out.write_bytes("sweep.png", &png)?;
        let timings = with_total(&self.timings, &[("render", t_render)]);
        super::commit_with_summary(out, timings, |t| self.summary_with(t))
    }
}

/// One shard directory as `merge` reads it.
struct ShardDir {
    dir: PathBuf,
    summary: Value,
    keys: Vec<String>,
    points: Vec<SweepPoint>,
}

fn read_shard(dir: &Path) -> Result<ShardDir> {
    let refuse = |why: String| Error::option("merge", dir.display(), why);
    let read = |name: &str| {
        crate::input::read_bounded(&dir.join(name), 1 << 30)
            .map_err(|r| r.words())
            .and_then(|b| String::from_utf8(b).map_err(|_| "is not UTF-8 text".to_string()))
            .map_err(|why| {
                refuse(format!(
                    "each directory must hold the sweep.csv and summary.json written by phasedp sweep ({name} {why})"
                ))
            })
    };
    let summary: Value = serde_json::from_str(&read("summary.json")?)
        .map_err(|e| refuse(format!("its summary.json is not JSON ({e})")))?;
    if summary["command"] != "sweep" || !summary["vary"].is_array() {
        return Err(refuse(
            "its summary.json was not written by phasedp sweep (of this version)".into(),
        ));
    }
    let path = dir.join("sweep.csv");
    let (keys, points) =
        crate::jobs::sweep::table::read_csv(&read("sweep.csv")?, &path.display().to_string())?;
    if points.is_empty() {
        return Err(refuse("its sweep.csv holds no points".into()));
    }
    Ok(ShardDir {
        dir: dir.to_path_buf(),
        summary,
        keys,
        points,
    })
}

/// Joins the tables of the shards of one sweep. Every shard must have the same keys, ranges,
/// scenario, grid and solver; together they must be every shard `0/N ... N−1/N` once, with every
/// point of the sweep present.
pub fn merge(dirs: &[PathBuf], progress: &dyn Progress) -> Result<SweepResult> {
    let t = Instant::now();
    if dirs.is_empty() {
        return Err(Error::option(
            "merge",
            "(no directory)",
            "name the shard directories to join",
        ));
    }
    let shards: Vec<ShardDir> = dirs.iter().map(|d| read_shard(d)).collect::<Result<_>>()?;
    let first = &shards[0];
    let same = ["vary", "scenario", "grid", "solve"];
    for s in &shards[1..] {
        if let Some(key) = same.iter().find(|k| s.summary[**k] != first.summary[**k]) {
            return Err(Error::option(
                "merge",
                s.dir.display(),
                format!(
                    "is not a shard of the same sweep as {}: its {key} differs",
                    first.dir.display()
                ),
            ));
        }
    }
    let vary: Vec<Vary> = serde_json::from_value(first.summary["vary"].clone()).map_err(|e| {
        Error::option(
            "merge",
            first.dir.display(),
            format!("its summary.json has a bad `vary` ({e})"),
        )
    })?;
    let total = check_varies(&vary)?;
    let shard_of = |s: &ShardDir| -> Result<Shard> {
        match &s.summary["shard"] {
            Value::Null => Ok(Shard { index: 0, count: 1 }),
            v => serde_json::from_value(v.clone()).map_err(|e| {
                Error::option(
                    "merge",
                    s.dir.display(),
                    format!("its summary.json has a bad `shard` ({e})"),
                )
            }),
        }
    };
    let ids: Vec<Shard> = shards.iter().map(shard_of).collect::<Result<_>>()?;
    let count = ids[0].count;
    let mut seen = vec![false; count];
    for (s, id) in shards.iter().zip(&ids) {
        if id.count != count || seen[id.index] {
            return Err(Error::option(
                "merge",
                s.dir.display(),
                format!(
                    "is shard {}/{}, which does not fit: give each shard I/{count} of one sweep once",
                    id.index, id.count
                ),
            ));
        }
        seen[id.index] = true;
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(Error::option(
            "merge",
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(" "),
            format!("shard {missing}/{count} is missing: give every shard of the sweep"),
        ));
    }
    let mut points: Vec<SweepPoint> = shards.iter().flat_map(|s| s.points.clone()).collect();
    points.sort_by_key(|p| p.index);
    points.dedup_by_key(|p| p.index);
    let complete = points.len() == total && points.iter().enumerate().all(|(k, p)| p.index == k);
    if !complete || first.keys != vary.iter().map(|v| v.key.clone()).collect::<Vec<_>>() {
        return Err(Error::option(
            "merge",
            first.dir.display(),
            format!(
                "the shards hold {} of the sweep's {total} points: a table was cut short or edited",
                points.len()
            ),
        ));
    }
    let scenario = scenario_of(&first.summary["scenario"]).map_err(|e| {
        Error::option(
            "merge",
            first.dir.display(),
            format!("its scenario cannot be read ({e})"),
        )
    })?;
    let options = SolveOptions {
        method: serde_json::from_value(first.summary["solve"]["method"].clone())
            .unwrap_or_default(),
        tolerance: first.summary["solve"]["tolerance_s"]
            .as_f64()
            .unwrap_or(1e-7) as f32,
        max_passes: first.summary["solve"]["max_passes"].as_u64().unwrap_or(50) as u32,
        dt: first.summary["solve"]["dt_s"].as_f64().map(|d| d as f32),
        threads: None,
        extrapolate: false,
    };
    // The merge itself computes nothing: it reports the CPU, as it runs there.
    let backend = Backend::Cpu.info();
    progress.update("point", total as u64, total as u64, "merged");
    Ok(SweepResult {
        unreachable: reasons(&scenario, &vary, &points)?,
        scenario,
        vary,
        shard: None,
        options,
        points,
        backend,
        timings: vec![("merge".into(), secs(t))],
    })
}

/// A scenario from its summary.json object (every key set through the scenario's own checks).
fn scenario_of(value: &Value) -> Result<Scenario> {
    let text = toml::to_string(value).map_err(|e| {
        Error::option(
            "merge",
            "summary.json",
            format!("its scenario is not a table ({e})"),
        )
    })?;
    let mut s = Scenario::default();
    s.apply_toml(&text, "summary.json")?;
    s.validate()?;
    Ok(s)
}

/// sweep's summary.json.
#[derive(Serialize)]
struct SweepSummary<'a> {
    #[serde(flatten)]
    base: Base<'a>,
    keys: Vec<String>,
    vary: &'a [Vary],
    points: usize,
    reachable_from_rest: usize,
    unreachable: Vec<UnreachableKey<'a>>,
    shard: Option<Shard>,
    solve: SweepSolveKey,
}

/// One of `"unreachable"`: a point the goal cannot be reached from, its values and why.
#[derive(Serialize)]
struct UnreachableKey<'a> {
    point: usize,
    values: BTreeMap<&'a str, f64>,
    unreachable_reason: &'a str,
}

/// `"solve"`: the solver of every point.
#[derive(Serialize)]
struct SweepSolveKey {
    method: crate::solver::dp::Method,
    tolerance_s: f32,
    max_passes: u32,
    dt_s: Option<f32>,
}
