//! `plan.png`: the phase plane with the tangent-cone field, the forward and backward curves, the
//! switch, the plan, the friction-limited stretches and the slide (the paper's Figs. 1(ii), 4, 5).

use super::{infeasible_colour, plot_error, render_png, short, viridis, Area};
use crate::error::Result;
use crate::model::tipping::family::{FrictionStretch, Slide};
use crate::model::tipping::plan::{Plan, PlanKind};
use crate::model::tipping::scenario::Scenario;
use crate::solver::cone::ConeField;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 820);

/// What the figure shows.
pub struct PlanFigure<'a> {
    /// The scenario.
    pub scenario: &'a Scenario,
    /// A coarse cone field for the background.
    pub field: &'a ConeField,
    /// The plan.
    pub plan: &'a Plan,
    /// Where the friction cone sets the limit along the plan.
    pub stretches: &'a [FrictionStretch],
    /// The slide, if the plan slides.
    pub slide: Option<&'a Slide>,
    /// Whether every palm motion passed the physics check.
    pub passed: bool,
    /// Why the curves failed, if the DP's rollout stands in.
    pub fallback: Option<&'a str>,
    /// Why there is no plan at all, if there is none.
    pub no_plan: Option<&'a str>,
}

/// Renders `plan.png`.
pub fn render(figure: &PlanFigure) -> Result<Vec<u8>> {
    render_png("plan.png", SIZE.0, SIZE.1, |root| draw(root, figure))
}

const FORWARD: RGBColor = RGBColor(30, 90, 220);
const BACKWARD: RGBColor = RGBColor(160, 40, 170);
const PLAN: RGBColor = RGBColor(255, 120, 0);
const FRICTION: RGBColor = RGBColor(0, 170, 90);
const SLIDE: RGBColor = RGBColor(220, 0, 0);

///
/// Long for a reason: a figure is drawn top to bottom in one place, so its layout reads in order.
fn draw(root: &Area, f: &PlanFigure) -> Result<()> {
    let what = "plan.png";
    let err = |e| plot_error(what, e);
    let grid = &f.field.grid;
    let plan = f.plan;
    let kind = plan.kind.describe();
    let title = format!("Phase-plane plan:  {}", super::scenario_line(f.scenario));
    let subtitle = if f.no_plan.is_some() {
        "No plan: the goal cannot be reached from the start while keeping rolling contact"
            .to_string()
    } else {
        format!(
            "{kind}: T = {:.2} ms{}; physics check {}",
            plan.duration() * 1e3,
            plan.switch.map_or(String::new(), |[a, b]| format!(
                ", switch at ({a:.3} rad, {b:.2} rad/s)"
            )),
            if f.passed { "passed" } else { "FAILED" }
        )
    };
    let (main, bar) = root.split_horizontally(SIZE.0 - 130);
    let (mut chart, pixels) = super::phase_chart(&main, grid, &title, what)?;
    // The feasible region, washed-out cone width, so the curves stand out.
    let width_max = f
        .field
        .lower
        .iter()
        .zip(&f.field.upper)
        .map(|(l, u)| u - l)
        .filter(|w| w.is_finite())
        .fold(0.0f32, f32::max)
        .max(1e-6) as f64;
    pixels.raster(root, grid, |(i, j), px, py| {
        let k = grid.index(i, j);
        if f.field.feasible[k] == 0 {
            infeasible_colour(px, py)
        } else {
            washed((f.field.upper[k] - f.field.lower[k]) as f64 / width_max)
        }
    });
    super::draw_phase_axes(&mut chart, &super::Plane::of_scenario(f.scenario), what)?;
    super::cone::draw_wedges(root, f.field, &pixels, (11, 12), 11.0, what)?;

    let path =
        |points: &[[f64; 2]]| -> Vec<(f64, f64)> { points.iter().map(|p| (p[0], p[1])).collect() };
    let plan_path: Vec<(f64, f64)> = plan.points.iter().map(|p| (p.theta, p.theta_dot)).collect();
    if f.no_plan.is_none() {
        chart
            .draw_series(std::iter::once(PathElement::new(
                plan_path.clone(),
                BLACK.stroke_width(7),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                plan_path,
                PLAN.stroke_width(4),
            )))
            .map_err(err)?
            .label(format!("the plan ({:.2} ms)", plan.duration() * 1e3))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], PLAN.stroke_width(4)));
    }
    let between = |t0: f64, t1: f64| -> Vec<(f64, f64)> {
        plan.points
            .iter()
            .filter(|p| p.t >= t0 && p.t <= t1)
            .map(|p| (p.theta, p.theta_dot))
            .collect()
    };
    for (n, s) in f.stretches.iter().enumerate() {
        let series = chart
            .draw_series(std::iter::once(PathElement::new(
                between(s.t.0, s.t.1),
                FRICTION.stroke_width(4),
            )))
            .map_err(err)?;
        if n == 0 {
            series
                .label("friction cone sets the limit (a sliding palm would not change θ'')")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], FRICTION.stroke_width(4))
                });
        }
    }
    if let Some(s) = f.slide {
        chart
            .draw_series(std::iter::once(PathElement::new(
                between(s.t.0, s.t.2),
                SLIDE.stroke_width(7),
            )))
            .map_err(err)?
            .label(format!(
                "the palm slides {} under the pivot (peak {:.1} mm/s)",
                super::length_text(s.distance.abs()),
                s.peak_speed.abs() * 1e3
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], SLIDE.stroke_width(7)));
    }
    // The curves over the plan, dashed, so that where the plan follows one both show.
    if !plan.backward_curve.is_empty() {
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                path(&plan.backward_curve),
                8,
                5,
                BACKWARD.stroke_width(3),
            )))
            .map_err(err)?
            .label("backward curve from the goal corner: full L")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BACKWARD.stroke_width(3)));
    }
    if plan.kind != PlanKind::DpRollout {
        let label = match plan.kind {
            PlanKind::FixedDuration { .. } => "forward curve: full U, then cruise (θ'' = 0)",
            _ => "forward curve: full U",
        };
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                path(&plan.forward_curve),
                8,
                5,
                FORWARD.stroke_width(3),
            )))
            .map_err(err)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], FORWARD.stroke_width(3)));
    }
    if let Some([a, b]) = plan.switch {
        chart
            .draw_series(std::iter::once(Cross::new(
                (a, b),
                9,
                BLACK.stroke_width(3),
            )))
            .map_err(err)?
            .label(format!("switch ({} rad, {} rad/s)", short(a), short(b)))
            .legend(|(x, y)| Cross::new((x + 8, y), 6, BLACK.stroke_width(3)));
    }
    super::draw_goal_and_start(
        &mut chart,
        &super::Plane::of_scenario(f.scenario),
        grid,
        what,
    )?;
    super::legend_swatch(
        &mut chart,
        super::INFEASIBLE_LABEL,
        super::INFEASIBLE_SWATCH,
        what,
    )?;
    super::draw_legend(&mut chart, SeriesLabelPosition::LowerLeft, what)?;
    root.draw(&Text::new(
        subtitle,
        (90, 44),
        (super::FONT, 15).into_font().color(&BLACK),
    ))
    .map_err(err)?;
    super::colour_bar_with(
        &bar,
        0.0..width_max,
        "background: cone width U − L (rad/s²)",
        width_max,
        washed,
    )?;
    let mut lines: Vec<String> = f
        .fallback
        .map(|why| format!("the curves failed: {why}"))
        .into_iter()
        .chain(f.no_plan.map(String::from))
        .flat_map(|text| super::wrap(&text, 120))
        .collect();
    lines.dedup();
    {
        for (n, line) in lines.iter().enumerate() {
            root.draw(&Text::new(
                line.clone(),
                (pixels.x.start + 10, pixels.y.start + 32 + 20 * n as i32),
                (super::FONT, 15).into_font().color(&RED),
            ))
            .map_err(err)?;
        }
    }
    Ok(())
}

/// Viridis washed out towards white, so the curves stand out over the cone's width.
fn washed(t: f64) -> RGBColor {
    let c = viridis(t);
    let wash = |x: u8| (255.0 - 0.35 * (255.0 - x as f64)).round() as u8;
    RGBColor(wash(c.0), wash(c.1), wash(c.2))
}
