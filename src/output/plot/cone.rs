//! `cone.png`: the feasible region shaded by the cone's width `U − L`, the infeasible region
//! hatched, and a lattice of wedges showing the allowed tangent directions (the paper's Fig. 1(ii)).

use super::{
    colour_bar, infeasible_colour, plot_error, render_png, viridis, Area, PhasePixels, Plane,
};
use crate::error::Result;
use crate::solver::cone::ConeField;
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1200, 820);

/// Wedges along θ and along θ̇.
const WEDGES: (usize, usize) = (13, 14);
/// Wedge radius, pixels.
const WEDGE_RADIUS: f64 = 13.0;

/// Renders `cone.png`.
pub fn render(field: &ConeField, plane: &Plane) -> Result<Vec<u8>> {
    render_png("cone.png", SIZE.0, SIZE.1, |root| draw(root, field, plane))
}

fn draw(root: &Area, field: &ConeField, plane: &Plane) -> Result<()> {
    let err = |e| plot_error("cone.png", e);
    let grid = &field.grid;
    let (main, bar) = root.split_horizontally(SIZE.0 - 130);
    let width_max = field
        .lower
        .iter()
        .zip(&field.upper)
        .map(|(l, u)| u - l)
        .filter(|w| w.is_finite())
        .fold(0.0f32, f32::max)
        .max(1e-6) as f64;

    let title = format!(
        "Feasible tangent cone, {} ∈ [L, U]:  {}",
        plane.accel, plane.line
    );
    let (mut chart, pixels) = super::phase_chart(&main, grid, &title, "cone.png")?;
    pixels.raster(root, grid, |(i, j), px, py| {
        let k = grid.index(i, j);
        if field.feasible[k] == 0 {
            infeasible_colour(px, py)
        } else {
            viridis((field.upper[k] - field.lower[k]) as f64 / width_max)
        }
    });
    super::draw_phase_axes(&mut chart, plane, "cone.png")?;

    draw_wedges(root, field, &pixels, WEDGES, WEDGE_RADIUS, "cone.png")?;

    super::draw_goal_and_start(&mut chart, plane, grid, "cone.png")?;
    super::legend_swatch(
        &mut chart,
        plane.infeasible,
        super::INFEASIBLE_SWATCH,
        "cone.png",
    )?;
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(err)?
        .label("allowed directions (dθ/dt, θ'') of motion")
        .legend(|(x, y)| {
            let fan = vec![(0, 0), (16, -7), (16, 7)];
            EmptyElement::at((x, y))
                + Polygon::new(fan.clone(), WHITE.filled())
                + PathElement::new([fan, vec![(0, 0)]].concat(), BLACK.stroke_width(1))
        });
    super::draw_legend(&mut chart, SeriesLabelPosition::UpperMiddle, "cone.png")?;

    colour_bar(&bar, 0.0..width_max, "cone width U − L (rad/s²)")
}

/// A lattice of `counts` wedges: at each sample state, the fan of directions `(θ̇, u)` for `u` in
/// `[L, U]`, drawn in pixel space (radius in pixels) so the fan shows the directions a trajectory
/// may take on the figure.
pub fn draw_wedges(
    root: &Area,
    field: &ConeField,
    pixels: &PhasePixels,
    counts: (usize, usize),
    radius: f64,
    what: &str,
) -> Result<()> {
    let grid = &field.grid;
    let (sx, sy) = (pixels.px_per_theta(), pixels.px_per_theta_dot());
    for a in 0..counts.0 {
        for b in 0..counts.1 {
            // Cell centres, so no sample sits on θ̇ = 0 where the fan degenerates to a line.
            let theta = grid.theta.min
                + (a as f64 + 0.5) / counts.0 as f64 * (grid.theta.max - grid.theta.min);
            let theta_dot = grid.theta_dot.min
                + (b as f64 + 0.5) / counts.1 as f64 * (grid.theta_dot.max - grid.theta_dot.min);
            let (i, j) = grid.nearest([theta, theta_dot]);
            let k = grid.index(i, j);
            if field.feasible[k] == 0 {
                continue;
            }
            let (theta, theta_dot) = (grid.theta.coord(i), grid.theta_dot.coord(j));
            let (lo, hi) = (field.lower[k] as f64, field.upper[k] as f64);
            let centre = pixels.pixel(theta, theta_dot);
            let mut fan = vec![centre];
            let steps = 16;
            for s in 0..=steps {
                let u = lo + (hi - lo) * s as f64 / steps as f64;
                let (dx, dy) = (theta_dot * sx, -u * sy);
                let norm = dx.hypot(dy).max(1e-12);
                fan.push((
                    centre.0 + (radius * dx / norm).round() as i32,
                    centre.1 + (radius * dy / norm).round() as i32,
                ));
            }
            let err = |e| plot_error(what, e);
            root.draw(&Polygon::new(fan.clone(), WHITE.mix(0.85).filled()))
                .map_err(err)?;
            fan.push(centre);
            root.draw(&PathElement::new(fan, BLACK.stroke_width(1)))
                .map_err(err)?;
            root.draw(&Circle::new(centre, 2, BLACK.filled()))
                .map_err(err)?;
        }
    }
    Ok(())
}
