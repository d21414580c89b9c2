//! `palm_family.png`: the family of palm and block motions in the x–y plane, drawn to scale, with
//! the block and the palm at a few instants (the paper's Fig. 1(iii)): every member tips the block
//! through the same θ(t) by a different palm motion.

use super::{plot_error, render_png, Area, FONT};
use crate::error::Result;
use crate::model::tipping::family::{Knot, Member};
use crate::model::tipping::physics::MemberCheck;
use crate::model::tipping::plan::Plan;
use crate::model::tipping::scenario::Scenario;
use crate::model::TippingModel;
use glam::DVec2;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1400, 1000);
/// Height of the strip of snapshots at the bottom, pixels.
const SNAPSHOTS: u32 = 350;
/// Instants at which the block and palm are drawn.
const INSTANTS: usize = 5;

/// What the figure shows.
pub struct FamilyFigure<'a> {
    /// The model (geometry).
    pub model: &'a TippingModel,
    /// The scenario.
    pub scenario: &'a Scenario,
    /// The members.
    pub members: &'a [Member],
    /// Their physics checks.
    pub checks: &'a [MemberCheck],
    /// The plan they share.
    pub plan: &'a Plan,
}

/// Member colours (a qualitative palette).
pub const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// The block's four corners (m) at a knot: the pivot, then counter-clockwise.
pub fn block_corners(scenario: &Scenario, knot: &Knot) -> [DVec2; 4] {
    let (l, w) = (scenario.block.length, scenario.block.width);
    let (s, c) = knot.theta.sin_cos();
    let turn = |x: f64, y: f64| knot.pivot + DVec2::new(c * x - s * y, s * x + c * y);
    [turn(0.0, 0.0), turn(l, 0.0), turn(l, w), turn(0.0, w)]
}

/// The knot at or just before `t`.
pub fn knot_at(member: &Member, t: f64) -> &Knot {
    let k = member.knots.partition_point(|k| k.t <= t).saturating_sub(1);
    &member.knots[k]
}

/// The palm drawn as a segment this many block lengths long, centred under the palm point.
pub const PALM_LENGTHS: f64 = 2.4;

/// Whether all members move the palm the same way (to a micrometre).
pub fn members_coincide(members: &[Member]) -> bool {
    members.iter().all(|m| {
        m.knots
            .iter()
            .zip(&members[0].knots)
            .all(|(a, b)| a.palm.distance(b.palm) < 1e-6)
    })
}

/// A chart in metres over the x–y plane.
pub type PlaneChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The block's outline through its four corners, filled and stroked.
pub fn draw_block(
    chart: &mut PlaneChart,
    corners: &[DVec2; 4],
    fill: ShapeStyle,
    stroke: ShapeStyle,
) -> Result<()> {
    let err = |e| plot_error("palm_family.png", e);
    let outline: Vec<(f64, f64)> = corners
        .iter()
        .chain(std::iter::once(&corners[0]))
        .map(|c| (c.x, c.y))
        .collect();
    chart
        .draw_series(std::iter::once(Polygon::new(outline.clone(), fill)))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(PathElement::new(outline, stroke)))
        .map_err(err)?;
    Ok(())
}

/// Renders `palm_family.png`.
pub fn render(figure: &FamilyFigure) -> Result<Vec<u8>> {
    render_png("palm_family.png", SIZE.0, SIZE.1, |root| draw(root, figure))
}

/// Data ranges `(x, y)` that show `points` with equal scale on a `width × height` pixel area.
pub fn equal_ranges(
    points: impl Iterator<Item = DVec2>,
    width: f64,
    height: f64,
    pad: f64,
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in points.filter(|p| p.is_finite()) {
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (DVec2::splat(-1.0), DVec2::splat(1.0)); // nothing finite to show
    }
    let span = (hi - lo).max(DVec2::splat(1e-3)) + DVec2::splat(2.0 * pad);
    let scale = (width / span.x).min(height / span.y);
    let centre = 0.5 * (lo + hi);
    let half = DVec2::new(width, height) / (2.0 * scale);
    (
        centre.x - half.x..centre.x + half.x,
        centre.y - half.y..centre.y + half.y,
    )
}

///
/// Long for a reason: a figure is drawn top to bottom in one place, so its layout reads in order.
fn draw(whole: &Area, f: &FamilyFigure) -> Result<()> {
    let what = "palm_family.png";
    if f.members.is_empty() {
        return whole
            .draw(&Text::new(
                "No plan, so no palm motions: the goal cannot be reached from the start while keeping rolling contact",
                (40, 60),
                (FONT, 20).into_font().color(&BLACK),
            ))
            .map_err(|e| plot_error(what, e));
    }
    let (root, strip) = whole.split_vertically(SIZE.1 - SNAPSHOTS);
    let root = &root;
    let err = |e| plot_error(what, e);
    let duration = f.plan.duration();
    let instants: Vec<f64> = (0..INSTANTS)
        .map(|k| duration * k as f64 / (INSTANTS - 1) as f64)
        .collect();
    let l = f.scenario.block.length;
    let palm_half = 0.5 * PALM_LENGTHS * l;
    let mut extent: Vec<DVec2> = Vec::new();
    for m in f.members {
        for k in m.knots.iter().step_by(m.knots.len().div_ceil(400).max(1)) {
            extent.push(k.palm);
            extent.push(k.centre(f.model));
        }
        for &t in &instants {
            let k = knot_at(m, t);
            extent.extend(block_corners(f.scenario, k));
            extent.push(k.palm - DVec2::new(palm_half, 0.0));
            // Room for the instant's label at the bar's right end.
            extent.push(k.palm + DVec2::new(palm_half + 0.9 * l, 0.0));
        }
    }
    let coincide = members_coincide(f.members);
    let passed = f.checks.iter().filter(|c| c.passed).count();
    let title = format!(
        "{} palm motions, one block motion (T = {:.1} ms): {passed}/{} pass the physics check{}",
        f.members.len(),
        duration * 1e3,
        f.checks.len(),
        if coincide && f.members.len() > 1 {
            "; all coincide: along this plan β has no room"
        } else {
            ""
        }
    );
    // The plotting area's size, for equal scale.
    let build = |x: std::ops::Range<f64>, y: std::ops::Range<f64>| {
        ChartBuilder::on(root)
            .caption(&title, (FONT, 20))
            .margin(12)
            .margin_right(24)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x, y)
            .map_err(|e| plot_error(what, e))
    };
    let probe = build(0.0..1.0, 0.0..1.0)?;
    let (px, py) = probe.plotting_area().get_pixel_range();
    drop(probe);
    let (xr, yr) = equal_ranges(
        extent.into_iter(),
        (px.end - px.start) as f64,
        (py.end - py.start) as f64,
        0.15 * l,
    );
    let mut chart = build(xr, yr)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(RGBColor(235, 235, 235))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(err)?;
    for (index, (m, check)) in f.members.iter().zip(f.checks).enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let step = m.knots.len().div_ceil(2000).max(1);
        let palm_path: Vec<(f64, f64)> = m
            .knots
            .iter()
            .step_by(step)
            .map(|k| (k.palm.x, k.palm.y))
            .collect();
        let centre_path: Vec<(f64, f64)> = m
            .knots
            .iter()
            .step_by(step)
            .map(|k| {
                let c = k.centre(f.model);
                (c.x, c.y)
            })
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(
                palm_path,
                colour.stroke_width(2),
            )))
            .map_err(err)?
            .label(format!(
                "{index}: {} ({})",
                m.name,
                if check.passed { "passes" } else { "FAILS" }
            ))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(3))
            });
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                centre_path,
                6,
                4,
                colour.mix(0.8).stroke_width(1),
            )))
            .map_err(err)?;
        for &t in &instants {
            let k = knot_at(m, t);
            let corners = block_corners(f.scenario, k);
            draw_block(
                &mut chart,
                &corners,
                colour.mix(0.12).filled(),
                colour.stroke_width(2),
            )?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![
                        (k.palm.x - palm_half, k.palm.y),
                        (k.palm.x + palm_half, k.palm.y),
                    ],
                    RGBColor(120, 120, 120).stroke_width(3),
                )))
                .map_err(err)?;
            if index == 0 {
                // The instant, at the right end of the palm bar.
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("t = {:.0} ms", t * 1e3),
                        (k.palm.x + palm_half + 0.05 * l, k.palm.y),
                        (FONT, 15).into_font().color(&BLACK),
                    )))
                    .map_err(err)?;
            }
        }
    }
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("solid: palm point under the pivot; dashed: block centre; grey bars: the palm")
        .legend(|(x, y)| {
            DashedPathElement::new(vec![(x, y), (x + 18, y)], 4, 3, BLACK.stroke_width(1))
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err)?;
    draw_snapshots(&strip, f, &instants)
}

/// One to-scale snapshot per instant, centred on the pivot: the block and the palm (the same for
/// every member, since θ(t) is), and each member's palm acceleration as an arrow from the pivot.
fn draw_snapshots(strip: &Area, f: &FamilyFigure, instants: &[f64]) -> Result<()> {
    let what = "palm_family.png";
    let err = |e| plot_error(what, e);
    let l = f.scenario.block.length;
    let accel_max = f
        .members
        .iter()
        .flat_map(|m| instants.iter().map(|&t| knot_at(m, t).palm_acc.length()))
        .fold(1e-9, f64::max);
    // Arrows up to 0.9 l long.
    let arrow_scale = 0.9 * l / accel_max;
    let (caption, row) = strip.split_vertically(28);
    let cells = row.split_evenly((1, instants.len()));
    for (cell, &t) in cells.iter().zip(instants) {
        let (w, h) = cell.dim_in_pixel();
        let span_x = 2.8 * l;
        let span_y = span_x * (h as f64 - 60.0) / (w as f64 - 50.0);
        let mut chart = ChartBuilder::on(cell)
            .caption(format!("t = {:.0} ms", t * 1e3), (FONT, 16))
            .margin(6)
            .x_label_area_size(28)
            .y_label_area_size(44)
            .build_cartesian_2d(-1.4 * l..1.4 * l, -l..span_y - l)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(3)
            .y_labels(4)
            .label_style((FONT, 12))
            .draw()
            .map_err(err)?;
        let reference = knot_at(&f.members[0], t);
        let corners = block_corners(f.scenario, reference).map(|c| c - reference.pivot);
        draw_block(
            &mut chart,
            &corners,
            RGBColor(200, 200, 200).filled(),
            BLACK.stroke_width(2),
        )?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(-1.3 * l, 0.0), (1.3 * l, 0.0)],
                RGBColor(120, 120, 120).stroke_width(3),
            )))
            .map_err(err)?;
        for (index, m) in f.members.iter().enumerate() {
            let colour = COLOURS[index % COLOURS.len()];
            let a = knot_at(m, t).palm_acc * arrow_scale;
            let tip = (a.x, a.y);
            let head = 0.12 * l;
            let dir = a.normalize_or_zero();
            let side = DVec2::new(-dir.y, dir.x);
            let back = a - head * dir;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), tip],
                    colour.stroke_width(3),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Polygon::new(
                    vec![
                        tip,
                        (back.x + 0.5 * head * side.x, back.y + 0.5 * head * side.y),
                        (back.x - 0.5 * head * side.x, back.y - 0.5 * head * side.y),
                    ],
                    colour.filled(),
                )))
                .map_err(err)?;
        }
    }
    caption
        .draw(&Text::new(
            format!(
                "Snapshots, to scale around the pivot (same block pose for every member); arrows: each member's palm acceleration, {:.1} m/s² per block length",
                l / arrow_scale
            ),
            (14, 6),
            (FONT, 15).into_font().color(&BLACK),
        ))
        .map_err(err)
}
