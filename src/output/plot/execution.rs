//! `execution.png`: the closed-loop runs against the plan. Top: θ(t) planned (black, dashed) and
//! executed (one line per run); middle: the normal force; bottom: the friction margin, both against
//! time, with zero marked (lift-off below, sliding at zero margin).

use super::{plot_error, render_png, short, Area, FONT};
use crate::error::Result;
use crate::model::tipping::execute::{Controller, RunReport};
use crate::model::tipping::plan::Plan;
use crate::model::tipping::scenario::{Margin, Scenario};
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1100, 1000);
const WHAT: &str = "execution.png";
/// Runs drawn at most (the first ones; the summary counts them all).
pub const MAX_RUNS_DRAWN: usize = 200;

/// What the figure shows.
pub struct ExecutionFigure<'a> {
    /// The planned scenario.
    pub scenario: &'a Scenario,
    /// The plan.
    pub plan: &'a Plan,
    /// The runs.
    pub runs: &'a [RunReport],
    /// The law.
    pub controller: Controller,
    /// How many runs succeeded.
    pub succeeded: usize,
    /// The plan's margins.
    pub margins: &'a Margin,
    /// The errors the plan did not know, in words (empty: none).
    pub conditions: String,
}

/// A colour per member: palm_family.png's palette, in the family's order.
fn member_colour(k: usize) -> RGBColor {
    super::family::COLOURS[k % super::family::COLOURS.len()]
}

/// Renders the figure.
pub fn render(f: &ExecutionFigure) -> Result<Vec<u8>> {
    render_png(WHAT, SIZE.0, SIZE.1, |root| draw(root, f))
}

///
/// Long for a reason: a figure is drawn top to bottom in one place, so its layout reads in order.
fn draw(root: &Area, f: &ExecutionFigure) -> Result<()> {
    let err = |e| plot_error(WHAT, e);
    root.fill(&WHITE).map_err(err)?;
    let m = f.margins;
    let title = format!(
        "closed loop ({}): {} of {} runs stand the block up without slip or lift-off",
        f.controller.name(),
        f.succeeded,
        f.runs.len()
    );
    let subtitle = format!(
        "plan {} s with margins: friction {}%, normal force ≥ {} N, palm {}%, speed {} rad/s   ·   μ {}, a ({}, {}) m/s², l {} m, w {} m",
        short(f.plan.duration()),
        short(100.0 * m.friction),
        short(m.normal_force),
        short(100.0 * m.palm_accel),
        short(m.speed),
        short(f.scenario.contact.friction),
        short(f.scenario.palm.max_accel[0]),
        short(f.scenario.palm.max_accel[1]),
        short(f.scenario.block.length),
        short(f.scenario.block.width),
    );
    let (head, body) = root.split_vertically(if f.conditions.is_empty() { 70 } else { 92 });
    head.draw(&Text::new(title, (20, 12), (FONT, 22)))
        .map_err(err)?;
    head.draw(&Text::new(subtitle, (20, 42), (FONT, 15)))
        .map_err(err)?;
    head.draw(&Text::new(f.conditions.clone(), (20, 64), (FONT, 15)))
        .map_err(err)?;
    let panels = body.split_evenly((3, 1));
    let t_end = f
        .runs
        .iter()
        .map(|r| r.time_s)
        .fold(f.plan.duration(), f64::max)
        .max(1e-3);
    // The member names, in their first order.
    let mut names: Vec<&str> = Vec::new();
    for r in f.runs {
        if !names.contains(&r.member.as_str()) {
            names.push(&r.member);
        }
    }
    let colour =
        |r: &RunReport| member_colour(names.iter().position(|n| *n == r.member).unwrap_or(0));
    let drawn = &f.runs[..f.runs.len().min(MAX_RUNS_DRAWN)];
    let width = if drawn.len() > names.len() { 1 } else { 2 };

    // θ(t).
    let theta_max = f
        .runs
        .iter()
        .flat_map(|r| r.samples.iter().map(|s| s.theta))
        .fold(f.scenario.goal.theta_min, f64::max)
        * 1.08;
    let mut chart = ChartBuilder::on(&panels[0])
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, 0.0..theta_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time  t  (s)")
        .y_desc("block angle  θ  (rad)")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(err)?;
    for r in drawn {
        let c = colour(r);
        chart
            .draw_series(LineSeries::new(
                r.samples.iter().map(|s| (s.t, s.theta)),
                c.stroke_width(width),
            ))
            .map_err(err)?;
    }
    for (k, name) in names.iter().enumerate() {
        let c = member_colour(k);
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(err)?
            .label(format!("executed: {name}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    let planned: Vec<(f64, f64)> = f.plan.points.iter().map(|p| (p.t, p.theta)).collect();
    chart
        .draw_series(DashedLineSeries::new(planned, 8, 5, BLACK.stroke_width(2)))
        .map_err(err)?
        .label("planned θ(t)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            [
                (0.0, f.scenario.goal.theta_min),
                (t_end, f.scenario.goal.theta_min),
            ],
            RGBColor(120, 120, 120).stroke_width(1),
        ))
        .map_err(err)?
        .label("goal: θ ≥ θ_min")
        .legend(|(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 18, y)],
                RGBColor(120, 120, 120).stroke_width(1),
            )
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .draw()
        .map_err(err)?;

    // The normal force and the friction margin.
    type Pick = fn(&crate::model::tipping::execute::Sample) -> f64;
    let rows: [(Pick, &str, f64); 2] = [
        (|s| s.normal_force_n, "normal force  f_n  (N)", 0.0),
        (
            |s| s.friction_margin,
            "friction margin  1 − |f_t| / (μ f_n)",
            0.0,
        ),
    ];
    for (panel, (pick, label, zero)) in panels[1..].iter().zip(rows) {
        let (lo, hi) = drawn
            .iter()
            .flat_map(|r| r.samples.iter().skip(1).map(pick))
            .filter(|x| x.is_finite())
            .fold((zero, zero), |(a, b), x| (a.min(x), b.max(x)));
        let pad = 0.06 * (hi - lo).max(1e-3);
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time  t  (s)")
            .y_desc(label)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, zero), (t_end, zero)],
                RGBColor(200, 0, 0).stroke_width(1),
            ))
            .map_err(err)?;
        for r in drawn {
            let c = colour(r);
            chart
                .draw_series(LineSeries::new(
                    r.samples.iter().skip(1).map(|s| (s.t, pick(s))),
                    c.stroke_width(width),
                ))
                .map_err(err)?;
        }
    }
    Ok(())
}
