//! `slide.png`: a plan's slide drawn so that it can be seen (the paper's Figs. 4–5): the pivot's
//! position along the palm over time, planned and as the physics simulation slid it, and the
//! palm's x acceleration against its bound, with the sliding stretch shaded.

use super::{length_text, plot_error, render_png, Area, FONT};
use crate::error::Result;
use crate::model::tipping::family::{Member, Slide};
use crate::model::tipping::physics::MemberCheck;
use crate::model::tipping::scenario::Scenario;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 800);
const WHAT: &str = "slide.png";
const PLANNED: RGBColor = RGBColor(220, 0, 0);
const SIMULATED: RGBColor = RGBColor(30, 30, 30);
const STRETCH: RGBColor = RGBColor(255, 225, 225);

/// What the figure shows.
pub struct SlideFigure<'a> {
    /// The scenario.
    pub scenario: &'a Scenario,
    /// The sliding member.
    pub member: &'a Member,
    /// Its physics check (with the simulated slide).
    pub check: &'a MemberCheck,
    /// The slide.
    pub slide: &'a Slide,
}

/// Renders `slide.png`.
pub fn render(figure: &SlideFigure) -> Result<Vec<u8>> {
    render_png(WHAT, SIZE.0, SIZE.1, |root| draw(root, figure))
}

///
/// Long for a reason: a figure is drawn top to bottom in one place, so its layout reads in order.
fn draw(root: &Area, f: &SlideFigure) -> Result<()> {
    let err = |e| plot_error(WHAT, e);
    let knots = &f.member.knots;
    let t_end = knots.last().map_or(1.0, |k| k.t).max(1e-9);
    let (ts, _, te) = f.slide.t;
    let a1 = f.scenario.palm.max_accel[0];
    let title = format!(
        "The pivot slides {} along the palm (the physics simulation: {})",
        length_text(f.slide.distance.abs()),
        length_text(f.check.simulated_slide_m.abs()),
    );
    let body = root.titled(&title, (FONT, 20)).map_err(err)?;
    body.draw(&Text::new(
        super::scenario_line(f.scenario),
        (100, 4),
        (FONT, 15).into_font().color(&BLACK),
    ))
    .map_err(err)?;
    let (top, bottom) = body.split_vertically(SIZE.1 / 2);

    // Top: the pivot's position along the palm, relative to where it started, mm.
    let planned: Vec<(f64, f64)> = knots
        .iter()
        .map(|k| (k.t * 1e3, (k.pivot.x - k.palm.x) * 1e3))
        .collect();
    let simulated: Vec<(f64, f64)> = std::iter::once((0.0, 0.0))
        .chain(f.check.slide_trace.iter().map(|&(t, x)| (t * 1e3, x * 1e3)))
        .collect();
    let (lo, hi) = planned
        .iter()
        .chain(&simulated)
        .fold((0.0f64, 0.0f64), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let pad = 0.1 * (hi - lo).max(1e-6);
    let mut chart = ChartBuilder::on(&top)
        .margin(12)
        .margin_top(28)
        .margin_right(24)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..t_end * 1e3, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(ts * 1e3, lo - pad), (te * 1e3, hi + pad)],
            STRETCH.filled(),
        )))
        .map_err(err)?
        .label("the sliding stretch: constant relative acceleration, then deceleration")
        .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 18, y + 6)], STRETCH.filled()));
    chart
        .configure_mesh()
        .x_desc("t (ms)")
        .y_desc("pivot along the palm (mm)")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(planned, PLANNED.stroke_width(4)))
        .map_err(err)?
        .label("planned: the palm moves under the pivot")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], PLANNED.stroke_width(4)));
    chart
        .draw_series(std::iter::once(plotters::element::DashedPathElement::new(
            simulated
                .iter()
                .step_by(simulated.len().div_ceil(600).max(1))
                .copied(),
            6,
            5,
            SIMULATED.stroke_width(2),
        )))
        .map_err(err)?
        .label("physics simulation (rigid body, Coulomb contact), dashed")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], SIMULATED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err)?;

    // Bottom: the palm's x acceleration, m/s², against ±a1.
    let mut chart = ChartBuilder::on(&bottom)
        .margin(12)
        .margin_right(24)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..t_end * 1e3, (-1.15 * a1)..(1.15 * a1))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(ts * 1e3, -1.15 * a1), (te * 1e3, 1.15 * a1)],
            STRETCH.filled(),
        )))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (ms)")
        .y_desc("palm acceleration q̈1 (m/s²)")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for bound in [-a1, a1] {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, bound), (t_end * 1e3, bound)],
                BLACK.stroke_width(1),
            )))
            .map_err(err)?;
    }
    chart
        .draw_series(LineSeries::new(
            knots.iter().map(|k| (k.t * 1e3, k.pivot_acc.x)),
            RGBColor(120, 120, 120).stroke_width(2),
        ))
        .map_err(err)?
        .label("the pivot's x acceleration (the rolling plan's palm)")
        .legend(|(x, y)| {
            PathElement::new(
                vec![(x, y), (x + 18, y)],
                RGBColor(120, 120, 120).stroke_width(2),
            )
        });
    chart
        .draw_series(LineSeries::new(
            knots.iter().map(|k| (k.t * 1e3, k.palm_acc.x)),
            PLANNED.stroke_width(2),
        ))
        .map_err(err)?
        .label(format!(
            "the sliding palm's x acceleration (bound ±{} m/s²)",
            super::short(a1)
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], PLANNED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err)?;
    Ok(())
}
