//! `sweep.png`: a line plot of the optimum against one swept key, or a heat map with labelled
//! contours over two.

use super::{colour_bar, contour, nice_step, plot_error, render_png, viridis, Area, FONT};
use crate::error::Result;
use crate::solver::grid::{Axis, Grid};
use plotters::prelude::*;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (1100, 760);
const WHAT: &str = "sweep.png";

/// What the figure draws of one point of a sweep.
#[derive(Clone, Debug)]
pub struct SweepPoint<'a> {
    /// The swept keys' values.
    pub values: &'a [f64],
    /// Whether the goal can be reached from the start.
    pub feasible_from_rest: bool,
    /// The DP's V(start), s.
    pub start_cost_s: Option<f64>,
    /// The exact one-switch bang-bang optimum, s, where it applies.
    pub bang_bang_s: Option<f64>,
}

/// Renders `sweep.png` for points sorted by index.
pub fn render(keys: &[String], points: &[SweepPoint<'_>], title: &str) -> Result<Vec<u8>> {
    render_png(WHAT, SIZE.0, SIZE.1, |root| {
        if keys.len() == 1 {
            line(root, &keys[0], points, title)
        } else {
            heat(root, keys, points, title)
        }
    })
}

fn line(root: &Area, key: &str, points: &[SweepPoint<'_>], title: &str) -> Result<()> {
    let err = |e| plot_error(WHAT, e);
    let xs: Vec<f64> = points.iter().map(|p| p.values[0]).collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    let (x0, x1) = if x1 > x0 {
        (x0, x1)
    } else {
        (x0 - 0.5, x0 + 0.5)
    };
    let ms = |v: Option<f64>| v.map(|t| t * 1e3);
    // Near a feasibility boundary the optimum grows without bound: the axis stops at three times
    // the median, and points above are drawn on the top edge with their value written.
    let mut finite: Vec<f64> = points.iter().filter_map(|p| ms(p.start_cost_s)).collect();
    finite.sort_by(f64::total_cmp);
    let median = finite.get(finite.len() / 2).copied().unwrap_or(1.0);
    let top = points
        .iter()
        .filter_map(|p| ms(p.start_cost_s).or(ms(p.bang_bang_s)))
        .fold(0.0f64, f64::max);
    let y_max = top.min(3.0 * median).max(1.0) * 1.1;
    let clip = |y: f64| y.min(y_max);
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 20))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, 0.0..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(key)
        .y_desc("time to stand the block up (ms)")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(err)?;
    let dp: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| ms(p.start_cost_s).map(|t| (p.values[0], clip(t))))
        .collect();
    let exact: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| ms(p.bang_bang_s).map(|t| (p.values[0], clip(t))))
        .collect();
    let off_scale: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| {
            ms(p.start_cost_s)
                .filter(|&t| t > y_max)
                .map(|t| (p.values[0], t))
        })
        .collect();
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    chart
        .draw_series(LineSeries::new(dp.clone(), blue.stroke_width(2)))
        .map_err(err)?;
    chart
        .draw_series(dp.iter().map(|&p| Circle::new(p, 4, blue.filled())))
        .map_err(err)?
        .label("DP optimum V(start)")
        .legend(move |(x, y)| Circle::new((x + 8, y), 4, blue.filled()));
    chart
        .draw_series(
            exact
                .iter()
                .map(|&(x, y)| Cross::new((x, y), 6, orange.stroke_width(2))),
        )
        .map_err(err)?
        .label("exact bang-bang optimum")
        .legend(move |(x, y)| Cross::new((x + 8, y), 6, orange.stroke_width(2)));
    for &(x, t) in &off_scale {
        chart
            .draw_series(std::iter::once(Text::new(
                format!("  {} ms (off scale)", super::short(t)),
                (x, y_max * 0.97),
                (FONT, 13).into_font().color(&BLACK),
            )))
            .map_err(err)?;
    }
    let unreachable: Vec<f64> = points
        .iter()
        .filter(|p| !p.feasible_from_rest)
        .map(|p| p.values[0])
        .collect();
    chart
        .draw_series(
            unreachable
                .iter()
                .map(|&x| TriangleMarker::new((x, y_max * 0.02), 7, RED.filled())),
        )
        .map_err(err)?
        .label("goal unreachable from rest")
        .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, RED.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err)
}

fn heat(root: &Area, keys: &[String], points: &[SweepPoint<'_>], title: &str) -> Result<()> {
    let err = |e| plot_error(WHAT, e);
    let axis = |k: usize| {
        let mut v: Vec<f64> = points.iter().map(|p| p.values[k]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let (xv, yv) = (axis(0), axis(1));
    let find = |v: &[f64], x: f64| v.iter().position(|&a| a == x).unwrap_or(0);
    let mut grid_v = vec![f32::INFINITY; xv.len() * yv.len()];
    for p in points {
        let (i, j) = (find(&xv, p.values[0]), find(&yv, p.values[1]));
        grid_v[j * xv.len() + i] = p.start_cost_s.map_or(f32::INFINITY, |t| (t * 1e3) as f32);
    }
    let max_ms = grid_v
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max)
        .max(1e-3) as f64;
    let half = |v: &[f64]| {
        if v.len() > 1 {
            (v[1] - v[0]) / 2.0
        } else {
            0.5
        }
    };
    let (hx, hy) = (half(&xv), half(&yv));
    let (main, bar) = root.split_horizontally(SIZE.0 - 130);
    let mut chart = ChartBuilder::on(&main)
        .caption(title, (FONT, 20))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            xv[0] - hx..xv[xv.len() - 1] + hx,
            yv[0] - hy..yv[yv.len() - 1] + hy,
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(keys[0].as_str())
        .y_desc(keys[1].as_str())
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(points.iter().map(|p| {
            let (x, y) = (p.values[0], p.values[1]);
            let colour = p
                .start_cost_s
                .map_or(RGBColor(210, 210, 210), |t| viridis(t * 1e3 / max_ms));
            Rectangle::new([(x - hx, y - hy), (x + hx, y + hy)], colour.filled())
        }))
        .map_err(err)?;
    if xv.len() > 1 && yv.len() > 1 {
        let g = Grid {
            theta: Axis {
                min: xv[0],
                max: xv[xv.len() - 1],
                n: xv.len(),
            },
            theta_dot: Axis {
                min: yv[0],
                max: yv[yv.len() - 1],
                n: yv.len(),
            },
        };
        let step = nice_step(max_ms, 8.0);
        let mut level = step;
        while level < max_ms {
            let segments = contour(&g, |i, j| grid_v[j * xv.len() + i], level as f32, 1);
            for &(a, b) in &segments {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![a, b],
                        WHITE.stroke_width(2),
                    )))
                    .map_err(err)?;
            }
            if let Some(&(a, b)) = segments.get(segments.len() / 2) {
                let at = ((a.0 + b.0) / 2.0, (a.1 + b.1) / 2.0);
                chart
                    .draw_series(std::iter::once(Text::new(
                        format!("{level:.0} ms"),
                        at,
                        (FONT, 14).into_font().color(&BLACK),
                    )))
                    .map_err(err)?;
            }
            level += step;
        }
    }
    colour_bar(
        &bar,
        0.0..max_ms,
        "DP optimum V(start) (ms); grey: unreachable",
    )
}
