//! `plan.png` of a problem of rows: the time-optimal profile in the (s, ṡ) plane over the
//! feasible region, with the maximum velocity curve, the two envelopes it is the least of
//! (reachable from the start, controllable to the goal) and its switch points.

use super::{infeasible_colour, plot_error, render_png, Area, Plane};
use crate::error::Result;
use crate::solver::cone::ConeField;
use crate::solver::rollout::Rollout;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 820);

/// What the figure shows.
pub struct ProfileFigure<'a> {
    /// The feasible region (a coarse field is enough).
    pub field: &'a ConeField,
    /// The plane: title line, axes, start and goal.
    pub plane: &'a Plane,
    /// The maximum velocity curve `(s, ṡ)`.
    pub limit: &'a [(f64, f64)],
    /// The profile `(s, ṡ)`; empty where there is none.
    pub profile: &'a [(f64, f64)],
    /// The envelopes `R` and `C` at the profile's `s` (NaN where undefined).
    pub envelopes: [&'a [(f64, f64)]; 2],
    /// The switch points `(s, ṡ)`.
    pub switches: &'a [(f64, f64)],
    /// The DP's rollout where the plan fell back to it.
    pub fallback: Option<&'a Rollout>,
    /// The line under the title.
    pub subtitle: String,
    /// Why there is no grid-free plan, where there is none.
    pub reason: Option<&'a str>,
    /// The speed cap of a plan of a given duration (None: the time-optimal plan).
    pub cruise: Option<f64>,
}

/// Renders `plan.png`.
pub fn render(figure: &ProfileFigure) -> Result<Vec<u8>> {
    render_png("plan.png", SIZE.0, SIZE.1, |root| draw(root, figure))
}

fn draw(root: &Area, f: &ProfileFigure) -> Result<()> {
    const WHAT: &str = "plan.png";
    let err = |e| plot_error(WHAT, e);
    let grid = &f.field.grid;
    let title = match f.cruise {
        Some(v) => format!(
            "Profile cruising at ṡ <= {}:  {}",
            crate::text::short(v),
            f.plane.line
        ),
        None => format!("Time-optimal profile:  {}", f.plane.line),
    };
    let (mut chart, pixels) = super::phase_chart(root, grid, &title, WHAT)?;
    let feasible = RGBColor(232, 240, 250);
    pixels.raster(root, grid, |(i, j), px, py| {
        if f.field.feasible[grid.index(i, j)] == 0 {
            infeasible_colour(px, py)
        } else {
            feasible
        }
    });
    super::draw_phase_axes(&mut chart, f.plane, WHAT)?;
    let finite = |points: &[(f64, f64)]| -> Vec<(f64, f64)> {
        points.iter().copied().filter(|p| p.1.is_finite()).collect()
    };
    let limit_colour = RGBColor(30, 30, 30);
    chart
        .draw_series(std::iter::once(PathElement::new(
            finite(f.limit),
            limit_colour.stroke_width(2),
        )))
        .map_err(err)?
        .label("maximum velocity curve (the cone closes above it)")
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 18, y)], limit_colour.stroke_width(2))
        });
    let styles = [
        (
            RGBColor(40, 120, 220),
            "reachable from the start: push at U",
        ),
        (
            RGBColor(20, 160, 90),
            "controllable to the goal: brake at L",
        ),
    ];
    for (points, (colour, label)) in f.envelopes.iter().zip(styles) {
        let path = finite(points);
        // Dashed: every other run of a few points.
        let runs: Vec<Vec<(f64, f64)>> = path.chunks(6).step_by(2).map(|c| c.to_vec()).collect();
        chart
            .draw_series(
                runs.into_iter()
                    .map(|run| PathElement::new(run, colour.stroke_width(2))),
            )
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    let orange = RGBColor(255, 80, 40);
    if !f.profile.is_empty() {
        chart
            .draw_series(std::iter::once(PathElement::new(
                f.profile.to_vec(),
                BLACK.stroke_width(6),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                f.profile.to_vec(),
                orange.stroke_width(3),
            )))
            .map_err(err)?
            .label(if f.cruise.is_some() {
                "the profile under the cruise cap (grid-free)"
            } else {
                "time-optimal profile (grid-free)"
            })
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], orange.stroke_width(3))
            });
        chart
            .draw_series(
                f.switches
                    .iter()
                    .map(|&p| Cross::new(p, 9, ShapeStyle::from(&BLACK).stroke_width(3))),
            )
            .map_err(err)?
            .label("switch points")
            .legend(|(x, y)| Cross::new((x + 8, y), 6, ShapeStyle::from(&BLACK).stroke_width(3)));
    }
    if let Some(rollout) = f.fallback {
        super::draw_trajectory(
            &mut chart,
            rollout,
            "the DP's rollout (no grid-free plan)",
            WHAT,
        )?;
    }
    super::draw_goal_and_start(&mut chart, f.plane, grid, WHAT)?;
    super::legend_swatch(
        &mut chart,
        f.plane.infeasible,
        super::INFEASIBLE_SWATCH,
        WHAT,
    )?;
    super::draw_legend(&mut chart, SeriesLabelPosition::UpperRight, WHAT)?;
    super::draw_subtitle(root, &f.subtitle, f.reason, 110, WHAT)
}
