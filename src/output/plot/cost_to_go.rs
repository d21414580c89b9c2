//! `cost_to_go.png`: the paper's Fig. 7: labelled isocontours of the time-optimal cost-to-go in
//! milliseconds, the optimal trajectory from the start, the goal set, and the unreachable and
//! infeasible regions.

use super::{
    contour, infeasible_colour, nice_step, plot_error, render_png, short, viridis, Area, Plane,
};
use crate::error::Result;
use crate::solver::grid::Grid;
use crate::solver::rollout::Rollout;
use plotters::prelude::*;

/// Colour of feasible states from which the goal cannot be reached.
const UNREACHABLE: RGBColor = RGBColor(238, 238, 238);

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 820);

/// What the figure shows.
pub struct CostToGoFigure<'a> {
    /// The grid.
    pub grid: &'a Grid,
    /// Cost-to-go, s, column-major (`value[i · ND + j]`, as the solvers hold it; +inf: unreachable).
    pub value: &'a [f32],
    /// 1 where rolling contact can be kept, row-major `(ND, NT)`.
    pub feasible: &'a [u8],
    /// The feedback rollout from the start.
    pub rollout: &'a Rollout,
    /// The problem's plane: title line, axes, start and goal.
    pub plane: &'a Plane,
    /// A line saying which method ran and what it found at the start.
    pub subtitle: String,
    /// Why the goal cannot be reached, where it cannot.
    pub reason: Option<&'a str>,
}

/// Renders `cost_to_go.png`.
pub fn render(figure: &CostToGoFigure) -> Result<Vec<u8>> {
    render_png("cost_to_go.png", SIZE.0, SIZE.1, |root| draw(root, figure))
}

fn draw(root: &Area, f: &CostToGoFigure) -> Result<()> {
    let err = |e| plot_error("cost_to_go.png", e);
    let grid = f.grid;
    let s = f.plane;
    let (main, bar) = root.split_horizontally(SIZE.0 - 130);

    // Colour and contour range: up to the 95th percentile of the finite values, in ms.
    let mut finite: Vec<f32> = f.value.iter().copied().filter(|v| v.is_finite()).collect();
    let cap_ms = if finite.is_empty() {
        1.0
    } else {
        let k = ((finite.len() - 1) as f64 * 0.95) as usize;
        let (_, p95, _) = finite.select_nth_unstable_by(k, f32::total_cmp);
        (*p95 as f64 * 1e3).max(1e-3)
    };
    let step_ms = nice_step(cap_ms, 12.0);

    let title = format!("Time-optimal cost-to-go (ms):  {}", s.line);
    let (mut chart, pixels) = super::phase_chart(&main, grid, &title, "cost_to_go.png")?;
    let value = |i: usize, j: usize| f.value[i * grid.nd() + j];
    pixels.raster(root, grid, |(i, j), px, py| {
        if f.feasible[grid.index(i, j)] == 0 {
            infeasible_colour(px, py)
        } else if value(i, j).is_finite() {
            viridis(value(i, j) as f64 * 1e3 / cap_ms)
        } else {
            UNREACHABLE
        }
    });
    super::draw_phase_axes(&mut chart, s, "cost_to_go.png")?;

    // Isocontours with labels.
    let stride = grid.nt().max(grid.nd()).div_ceil(600).max(1);
    let mut level = step_ms;
    let mut labels = Vec::new();
    while level <= cap_ms * 1.0001 {
        let segments = contour(grid, value, (level * 1e-3) as f32, stride);
        for &(a, b) in &segments {
            root.draw(&PathElement::new(
                vec![pixels.pixel(a.0, a.1), pixels.pixel(b.0, b.1)],
                WHITE.mix(0.9).stroke_width(2),
            ))
            .map_err(err)?;
        }
        // Label where the contour is furthest from the trajectory, preferring the middle of θ.
        let label_at = segments
            .iter()
            .map(|&(a, b)| ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0))
            .filter(|&(t, _)| t > grid.theta.min + 0.08 * (grid.theta.max - grid.theta.min))
            .max_by(|p, q| label_score(p, f, grid).total_cmp(&label_score(q, f, grid)));
        if let Some(p) = label_at {
            labels.push((p, level));
        }
        level += step_ms;
    }
    for (at, level) in labels {
        super::draw_contour_label(root, &pixels, at, &format!("{level:.0}"), "cost_to_go.png")?;
    }

    // The optimal trajectory, the goal and the start.
    let label = if f.rollout.reached_goal {
        "time-optimal trajectory (feedback rollout)"
    } else {
        "rollout (did not reach the goal)"
    };
    super::draw_trajectory(&mut chart, f.rollout, label, "cost_to_go.png")?;
    super::draw_goal_and_start(&mut chart, s, grid, "cost_to_go.png")?;
    super::legend_swatch(
        &mut chart,
        "feasible, but the goal cannot be reached",
        UNREACHABLE,
        "cost_to_go.png",
    )?;
    super::legend_swatch(
        &mut chart,
        s.infeasible,
        super::INFEASIBLE_SWATCH,
        "cost_to_go.png",
    )?;
    super::draw_legend(&mut chart, SeriesLabelPosition::LowerLeft, "cost_to_go.png")?;
    super::draw_subtitle(root, &f.subtitle, f.reason, 110, "cost_to_go.png")?;

    // Values above the 95th percentile share the top colour: the bar's triangle says so.
    let max_ms = f
        .value
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max) as f64
        * 1e3;
    super::colour_bar_extended(
        &bar,
        0.0..cap_ms,
        &format!(
            "cost-to-go (ms), contours every {step_ms} ms; top colour: {} ms and above",
            short(cap_ms)
        ),
        max_ms,
    )
}

/// Prefers label positions far from the trajectory and from the plot's edges.
fn label_score(p: &(f64, f64), f: &CostToGoFigure, grid: &Grid) -> f64 {
    let (sx, sy) = (
        grid.theta.max - grid.theta.min,
        grid.theta_dot.max - grid.theta_dot.min,
    );
    let from_path = f
        .rollout
        .samples
        .iter()
        .step_by(8)
        .map(|q| ((q.theta - p.0) / sx).hypot((q.theta_dot - p.1) / sy))
        .fold(f64::INFINITY, f64::min);
    let from_middle = ((p.0 - grid.theta.min) / sx - 0.5).abs();
    from_path.min(0.12) - 0.3 * from_middle
}
