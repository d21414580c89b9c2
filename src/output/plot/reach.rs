//! `reach.png`: the feasible region, the backward and forward reachable sets and the funnel as
//! distinct overlays, isochrones of time-to-come, the time-optimal trajectory, start and goal.

use super::{contour, infeasible_colour, nice_step, plot_error, render_png, short, Area};
use crate::error::Result;
use crate::solver::reach::Reach;
use crate::solver::rollout::Rollout;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 820);

const NEITHER: RGBColor = RGBColor(238, 238, 238);
const BACKWARD: RGBColor = RGBColor(158, 202, 225);
const FORWARD: RGBColor = RGBColor(253, 190, 133);
const BOTH: RGBColor = RGBColor(188, 189, 220);
const FUNNEL: RGBColor = RGBColor(49, 163, 84);
const WITHIN: RGBColor = RGBColor(140, 70, 10);

/// What the figure shows.
pub struct ReachFigure<'a> {
    /// Both fields.
    pub reach: &'a Reach,
    /// Row-major feasibility flags.
    pub feasible: &'a [u8],
    /// The time-optimal rollout.
    pub rollout: &'a Rollout,
    /// The problem's plane: title line, axes, start and goal.
    pub plane: &'a super::Plane,
    /// The funnel's budget, s (None where the goal cannot be reached).
    pub budget: Option<f64>,
    /// The budget the funnel is drawn with: `budget`, or −inf where the budget is below the
    /// optimum and the funnel is empty.
    pub funnel_budget: f64,
    /// A line with the optimum and the budget.
    pub subtitle: String,
    /// Why the goal cannot be reached, where it cannot.
    pub reason: Option<&'a str>,
}

/// Renders `reach.png`.
pub fn render(figure: &ReachFigure) -> Result<Vec<u8>> {
    render_png("reach.png", SIZE.0, SIZE.1, |root| draw(root, figure))
}

///
/// Long for a reason: a figure is drawn top to bottom in one place, so its layout reads in order.
fn draw(root: &Area, f: &ReachFigure) -> Result<()> {
    const WHAT: &str = "reach.png";
    let err = |e| plot_error(WHAT, e);
    let r = f.reach;
    let grid = &r.grid;
    let s = f.plane;
    let nd = grid.nd();
    let scenario = &s.line;
    let title = match f.budget {
        Some(b) => format!(
            "Reachable sets and the funnel within {} ms:  {scenario}",
            short(b * 1e3)
        ),
        None => format!("Reachable sets (the goal cannot be reached: no funnel):  {scenario}"),
    };
    let budget = f.budget.unwrap_or(f64::NEG_INFINITY) as f32;
    let (mut chart, pixels) = super::phase_chart(root, grid, &title, "reach.png")?;
    pixels.raster(root, grid, |(i, j), px, py| {
        let k = i * nd + j;
        let (go, come) = (r.time_to_go[k].is_finite(), r.time_to_come[k].is_finite());
        if f.feasible[grid.index(i, j)] == 0 {
            infeasible_colour(px, py)
        } else if r.in_funnel(k, f.funnel_budget) {
            FUNNEL
        } else if r.time_to_come[k] <= budget && (px + py) % 9 < 2 {
            // Reachable from the start within the budget: hatched over whatever lies beneath.
            WITHIN
        } else if go && come {
            BOTH
        } else if go {
            BACKWARD
        } else if come {
            FORWARD
        } else {
            NEITHER
        }
    });
    super::draw_phase_axes(&mut chart, s, "reach.png")?;

    // Isochrones of time-to-come, labelled in ms.
    let come = |i: usize, j: usize| r.time_to_come[i * nd + j];
    let max_ms = r
        .time_to_come
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max) as f64
        * 1e3;
    // Isochrones at a round step near the budget, but never more than 24 of them (a budget far
    // below the longest time-to-come would otherwise draw thousands).
    let mut step_ms = nice_step(f.budget.map_or(max_ms, |b| b * 1e3).max(1e-3), 8.0);
    if max_ms / step_ms > 24.0 {
        step_ms = nice_step(max_ms, 8.0);
    }
    let stride = grid.nt().max(grid.nd()).div_ceil(600).max(1);
    let mut level = step_ms;
    while level < max_ms {
        let segments = contour(grid, come, (level * 1e-3) as f32, stride);
        for &(a, b) in &segments {
            root.draw(&PathElement::new(
                vec![pixels.pixel(a.0, a.1), pixels.pixel(b.0, b.1)],
                RGBColor(90, 50, 0).stroke_width(1),
            ))
            .map_err(err)?;
        }
        if let Some(&(a, b)) = segments.get(segments.len() / 2) {
            let at = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
            super::draw_contour_label(root, &pixels, at, &format!("{level:.0}"), WHAT)?;
        }
        level += step_ms;
    }

    super::draw_trajectory(&mut chart, f.rollout, "time-optimal trajectory", WHAT)?;
    super::draw_goal_and_start(&mut chart, s, grid, WHAT)?;
    super::legend_swatch(
        &mut chart,
        "funnel: time-to-come + time-to-go within the budget",
        FUNNEL,
        WHAT,
    )?;
    if f.budget.is_some() {
        super::legend_swatch(
            &mut chart,
            "reachable from the start within the budget (brown hatching)",
            WITHIN,
            WHAT,
        )?;
    }
    super::legend_swatch(
        &mut chart,
        "reachable from the start and can reach the goal",
        BOTH,
        WHAT,
    )?;
    super::legend_swatch(
        &mut chart,
        "can reach the goal (backward reachable)",
        BACKWARD,
        WHAT,
    )?;
    super::legend_swatch(
        &mut chart,
        "reachable from the start (forward reachable)",
        FORWARD,
        WHAT,
    )?;
    super::legend_swatch(&mut chart, "feasible, neither", NEITHER, WHAT)?;
    super::legend_swatch(&mut chart, s.infeasible, super::INFEASIBLE_SWATCH, WHAT)?;
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("isochrones of time-to-come (ms)")
        .legend(|(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 18, y)],
                RGBColor(90, 50, 0).stroke_width(1),
            )
        });
    super::draw_legend(&mut chart, SeriesLabelPosition::LowerLeft, WHAT)?;
    super::draw_subtitle(root, &f.subtitle, f.reason, 120, WHAT)?;
    Ok(())
}
