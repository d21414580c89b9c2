//! Figures: a phase-plane canvas (axes, raster fields, colour bar, legend) shared by every plot,
//! and one module per figure.

pub mod animate;
pub mod cone;
pub mod cost_to_go;
pub mod execution;
pub mod family;
pub mod plan;
pub mod profile;
pub mod reach;
pub mod slide;
pub mod sweep;

use crate::error::{Error, Result};
use crate::solver::grid::Grid;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::sync::Once;

/// The font every figure uses (DejaVu Sans, embedded so a bare machine renders the same).
const FONT_BYTES: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");
/// The family name figures ask for.
pub const FONT: &str = "sans-serif";

pub(crate) fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font, checked by the plotting tests.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// A drawing area over an RGB buffer.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Renders a `width × height` figure through `draw` and encodes it as PNG bytes.
pub fn render_png(
    what: &str,
    width: u32,
    height: u32,
    draw: impl FnOnce(&Area) -> Result<()>,
) -> Result<Vec<u8>> {
    register_font();
    let mut rgb = vec![255u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| plot_error(what, e))?;
    }
    let image = image::RgbImage::from_raw(width, height, rgb)
        .ok_or_else(|| plot_error(what, "buffer size mismatch"))?;
    let mut png = Vec::new();
    image
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| plot_error(what, e))?;
    Ok(png)
}

/// Wraps a drawing backend's error.
pub fn plot_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Plot {
        what: what.to_string(),
        message: e.to_string(),
    }
}

/// Viridis, sampled at 9 points, for `t` in [0, 1].
pub fn viridis(t: f64) -> RGBColor {
    const STOPS: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 81, 139),
        (44, 113, 142),
        (33, 144, 141),
        (39, 173, 129),
        (92, 200, 99),
        (170, 220, 50),
        (253, 231, 37),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let k = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - k as f64;
    let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * f).round() as u8;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Colour of infeasible states: a light grey hatched with darker diagonal lines.
pub fn infeasible_colour(px: i32, py: i32) -> RGBColor {
    if (px + py).rem_euclid(9) < 2 {
        RGBColor(150, 150, 150)
    } else {
        RGBColor(222, 222, 222)
    }
}

/// The plotting rectangle of a phase-plane chart in pixels, with the data ranges it shows.
#[derive(Clone, Debug)]
pub struct PhasePixels {
    /// Pixel columns of the plotting area.
    pub x: Range<i32>,
    /// Pixel rows of the plotting area (top to bottom).
    pub y: Range<i32>,
    /// θ range shown, rad.
    pub theta: Range<f64>,
    /// θ̇ range shown, rad/s.
    pub theta_dot: Range<f64>,
}

impl PhasePixels {
    /// The state at the centre of pixel `(px, py)`.
    pub fn state(&self, px: i32, py: i32) -> (f64, f64) {
        let fx = (px - self.x.start) as f64 + 0.5;
        let fy = (py - self.y.start) as f64 + 0.5;
        let theta = self.theta.start + fx / self.width() * (self.theta.end - self.theta.start);
        let theta_dot =
            self.theta_dot.end - fy / self.height() * (self.theta_dot.end - self.theta_dot.start);
        (theta, theta_dot)
    }

    /// The pixel of a state.
    pub fn pixel(&self, theta: f64, theta_dot: f64) -> (i32, i32) {
        let fx = (theta - self.theta.start) / (self.theta.end - self.theta.start) * self.width();
        let fy = (self.theta_dot.end - theta_dot) / (self.theta_dot.end - self.theta_dot.start)
            * self.height();
        (
            self.x.start + fx.round() as i32,
            self.y.start + fy.round() as i32,
        )
    }

    /// Pixels per rad along θ.
    pub fn px_per_theta(&self) -> f64 {
        self.width() / (self.theta.end - self.theta.start)
    }

    /// Pixels per rad/s along θ̇.
    pub fn px_per_theta_dot(&self) -> f64 {
        self.height() / (self.theta_dot.end - self.theta_dot.start)
    }

    fn width(&self) -> f64 {
        (self.x.end - self.x.start) as f64
    }

    fn height(&self) -> f64 {
        (self.y.end - self.y.start) as f64
    }

    /// Paints every pixel with `colour((i, j), px, py)` of the grid node nearest its centre.
    pub fn raster(
        &self,
        area: &Area,
        grid: &Grid,
        colour: impl Fn((usize, usize), i32, i32) -> RGBColor,
    ) {
        // θ depends on the column alone and θ̇ on the row alone: the nearest node's two indices
        // are looked up once per column and once per row, not once per pixel.
        let columns: Vec<usize> = self
            .x
            .clone()
            .map(|px| grid.theta.nearest(self.state(px, self.y.start).0))
            .collect();
        for py in self.y.clone() {
            let j = grid.theta_dot.nearest(self.state(self.x.start, py).1);
            for (px, &i) in self.x.clone().zip(&columns) {
                let _ = area.draw_pixel((px, py), &colour((i, j), px, py));
            }
        }
    }
}

/// A vertical colour bar in `area` for values `range` with a label, viridis from bottom to top.
pub fn colour_bar(area: &Area, range: Range<f64>, label: &str) -> Result<()> {
    colour_bar_extended(area, range.clone(), label, range.end)
}

/// [`colour_bar`] for data reaching `max`: where `max` is above the range, the bar ends in a
/// triangle of the top colour (matplotlib's `extend="max"`) labelled with the largest value, so
/// a saturated band is marked as saturated.
pub fn colour_bar_extended(area: &Area, range: Range<f64>, label: &str, max: f64) -> Result<()> {
    colour_bar_with(area, range, label, max, viridis)
}

/// [`colour_bar_extended`] with the colour map `colour` (of `t` in [0, 1]).
pub fn colour_bar_with(
    area: &Area,
    range: Range<f64>,
    label: &str,
    max: f64,
    colour: impl Fn(f64) -> RGBColor,
) -> Result<()> {
    let mut chart = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(70)
        .margin_right(10)
        .x_label_area_size(0)
        .y_label_area_size(0)
        .right_y_label_area_size(60)
        .build_cartesian_2d(0.0..1.0, range.clone())
        .map_err(|e| plot_error("colour bar", e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(label)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| plot_error("colour bar", e))?;
    let (lo, hi) = (range.start, range.end);
    let steps = 200;
    chart
        .draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * k as f64 / steps as f64;
            let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
            let t = (k as f64 + 0.5) / steps as f64;
            Rectangle::new([(0.0, a), (1.0, b)], colour(t).filled())
        }))
        .map_err(|e| plot_error("colour bar", e))?;
    if max > hi * (1.0 + 1e-6) {
        // The plotting area's pixels are the backend's; `area` draws relative to its corner.
        let (x, y) = chart.plotting_area().get_pixel_range();
        let (bx, by) = area.get_base_pixel();
        let (x, top) = (x.start - bx..x.end - bx, y.start - by - 1);
        area.draw(&Polygon::new(
            vec![
                (x.start, top),
                (x.end - 1, top),
                ((x.start + x.end) / 2, top - 26),
            ],
            colour(1.0).filled(),
        ))
        .map_err(|e| plot_error("colour bar", e))?;
        area.draw(&Text::new(
            format!("max {}", short(max)),
            (x.start - 6, top - 48),
            (FONT, 14).into_font().color(&BLACK),
        ))
        .map_err(|e| plot_error("colour bar", e))?;
    }
    Ok(())
}

/// Axis label of θ̇ (the combining dot does not render reliably; write it out).
pub const THETA_DOT_LABEL: &str = "angular velocity  dθ/dt  (rad/s)";
/// Axis label of θ.
pub const THETA_LABEL: &str = "block angle  θ  (rad)";

/// A contour segment between two states `(θ, θ̇)`.
pub type Segment = ((f64, f64), (f64, f64));

/// Marching squares: the segments where the field `at(i, j)` crosses `level`, on every
/// `stride`-th node (cells with a non-finite corner are skipped).
pub fn contour(
    grid: &Grid,
    at: impl Fn(usize, usize) -> f32,
    level: f32,
    stride: usize,
) -> Vec<Segment> {
    let mut out = Vec::new();
    let (nt, nd) = (grid.nt(), grid.nd());
    let mut j = 0;
    while j + stride < nd {
        let mut i = 0;
        while i + stride < nt {
            let (i1, j1) = (i + stride, j + stride);
            let corners = [(i, j), (i1, j), (i1, j1), (i, j1)];
            let values = corners.map(|(a, b)| at(a, b));
            if values.iter().all(|v| v.is_finite()) {
                let mut points = Vec::with_capacity(4);
                for e in 0..4 {
                    let (a, b) = (e, (e + 1) % 4);
                    let (va, vb) = (values[a], values[b]);
                    if (va < level) != (vb < level) {
                        let t = ((level - va) / (vb - va)) as f64;
                        let (pa, pb) = (corners[a], corners[b]);
                        let theta = grid.theta.coord(pa.0)
                            + t * (grid.theta.coord(pb.0) - grid.theta.coord(pa.0));
                        let theta_dot = grid.theta_dot.coord(pa.1)
                            + t * (grid.theta_dot.coord(pb.1) - grid.theta_dot.coord(pa.1));
                        points.push((theta, theta_dot));
                    }
                }
                if points.len() >= 2 {
                    out.push((points[0], points[1]));
                }
                if points.len() == 4 {
                    out.push((points[2], points[3]));
                }
            }
            i += stride;
        }
        j += stride;
    }
    out
}

/// A "nice" step (1, 2 or 5 times a power of ten) giving about `count` levels up to `max`.
pub fn nice_step(max: f64, count: f64) -> f64 {
    let raw = (max / count).max(1e-12);
    let power = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * power)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * power)
}

/// A length in the unit that reads best: µm below 1 mm, mm below 1 m, else m.
pub fn length_text(metres: f64) -> String {
    if metres < 1e-3 {
        format!("{:.2} µm", metres * 1e6)
    } else if metres < 1.0 {
        format!("{:.2} mm", metres * 1e3)
    } else {
        format!("{metres:.3} m")
    }
}

pub use crate::text::short;

/// The line under a phase-plane figure's title, and in red below it, wrapped at `width`
/// characters, why the goal cannot be reached where it cannot.
pub fn draw_subtitle(
    root: &Area,
    subtitle: &str,
    reason: Option<&str>,
    width: usize,
    what: &str,
) -> Result<()> {
    let lines = reason.map_or(Vec::new(), |r| wrap(r, width));
    let texts =
        std::iter::once((subtitle.to_string(), BLACK)).chain(lines.into_iter().map(|l| (l, RED)));
    for (n, (text, colour)) in texts.enumerate() {
        root.draw(&Text::new(
            text,
            (90, 44 + 22 * n as i32),
            (FONT, 15).into_font().color(&colour),
        ))
        .map_err(|e| plot_error(what, e))?;
    }
    Ok(())
}

/// The scenario in a title: `l = 0.1 m, w = 0.08 m, μ = 1.5, a = (10, 5) m/s², g = 9.81 m/s²`.
pub fn scenario_line(s: &crate::model::tipping::scenario::Scenario) -> String {
    format!(
        "l = {} m, w = {} m, μ = {}, a = ({}, {}) m/s², g = {} m/s²",
        short(s.block.length),
        short(s.block.width),
        short(s.contact.friction),
        short(s.palm.max_accel[0]),
        short(s.palm.max_accel[1]),
        short(s.world.gravity)
    )
}

/// What a phase-plane figure says of its problem: a line for the title, the axes' names, the
/// start and the goal. The block's ([`Plane::of_scenario`]) or a problem of rows'.
#[derive(Clone, Debug, PartialEq)]
pub struct Plane {
    /// The problem in a title ([`scenario_line`] for the block).
    pub line: String,
    /// The horizontal axis' label ([`THETA_LABEL`]).
    pub x_label: String,
    /// The vertical axis' label ([`THETA_DOT_LABEL`]).
    pub y_label: String,
    /// The acceleration's name in titles: `θ''` or `s''`.
    pub accel: &'static str,
    /// The legend's label of the infeasible region ([`INFEASIBLE_LABEL`]).
    pub infeasible: &'static str,
    /// The start state.
    pub start: [f64; 2],
    /// The goal set: from this coordinate to the grid's right edge.
    pub goal_min: f64,
    /// The goal set's velocity range.
    pub goal_dot: [f64; 2],
}

impl Plane {
    /// The block's plane.
    pub fn of_scenario(s: &crate::model::tipping::scenario::Scenario) -> Plane {
        Plane {
            line: scenario_line(s),
            x_label: THETA_LABEL.into(),
            y_label: THETA_DOT_LABEL.into(),
            accel: "θ''",
            infeasible: INFEASIBLE_LABEL,
            start: s.start.state,
            goal_min: s.goal.theta_min,
            goal_dot: s.goal.theta_dot,
        }
    }
}

/// A chart over the (θ, θ̇) plane.
pub type PhaseChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Draws the goal set (a red box to the grid's right edge) and the start (a red dot), with their
/// legend entries.
pub fn draw_goal_and_start(
    chart: &mut PhaseChart,
    plane: &Plane,
    grid: &Grid,
    what: &str,
) -> Result<()> {
    let err = |e| plot_error(what, e);
    let [g0, g1] = plane.goal_dot;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(plane.goal_min, g0), (grid.theta.max, g1)],
            ShapeStyle::from(&RED).stroke_width(3),
        )))
        .map_err(err)?
        .label("goal set")
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 6), (x + 16, y + 6)],
                ShapeStyle::from(&RED).stroke_width(3),
            )
        });
    let [s0, s1] = plane.start;
    chart
        .draw_series(std::iter::once(Circle::new(
            (s0, s1),
            7,
            ShapeStyle::from(&RED).filled(),
        )))
        .map_err(err)?
        .label("start")
        .legend(|(x, y)| Circle::new((x + 8, y), 6, ShapeStyle::from(&RED).filled()));
    Ok(())
}

/// A legend entry with a filled square swatch and nothing drawn on the chart.
pub fn legend_swatch(
    chart: &mut PhaseChart,
    label: &str,
    colour: RGBColor,
    what: &str,
) -> Result<()> {
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
        .map_err(|e| plot_error(what, e))?
        .label(label)
        .legend(move |(x, y)| Rectangle::new([(x, y - 7), (x + 16, y + 7)], colour.filled()));
    Ok(())
}

/// Draws the legend box at `position`.
pub fn draw_legend<'a, 'b: 'a>(
    chart: &mut PhaseChart<'a, 'b>,
    position: SeriesLabelPosition,
    what: &str,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(|e| plot_error(what, e))
}

/// Colour of the swatch of the infeasible region in legends.
pub const INFEASIBLE_SWATCH: RGBColor = RGBColor(175, 175, 175);
/// Label of the infeasible region in legends.
pub const INFEASIBLE_LABEL: &str = "infeasible: rolling contact is lost";

/// A phase-plane chart on `area` titled `title`, and its plotting rectangle in pixels.
pub fn phase_chart<'a, 'b>(
    area: &'a Area<'b>,
    grid: &Grid,
    title: &str,
    what: &str,
) -> Result<(PhaseChart<'a, 'b>, PhasePixels)> {
    let chart = ChartBuilder::on(area)
        .caption(title, (FONT, 20))
        .margin(12)
        .margin_right(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            grid.theta.min..grid.theta.max,
            grid.theta_dot.min..grid.theta_dot.max,
        )
        .map_err(|e| plot_error(what, e))?;
    let (x, y) = chart.plotting_area().get_pixel_range();
    let pixels = PhasePixels {
        x,
        y,
        theta: grid.theta.min..grid.theta.max,
        theta_dot: grid.theta_dot.min..grid.theta_dot.max,
    };
    Ok((chart, pixels))
}

/// Axes with ticks and the plane's labels (drawn after the raster, which would cover them).
pub fn draw_phase_axes(chart: &mut PhaseChart, plane: &Plane, what: &str) -> Result<()> {
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(plane.x_label.as_str())
        .y_desc(plane.y_label.as_str())
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(|e| plot_error(what, e))
}

/// A trajectory as a thick orange line with a dark outline, with a legend entry.
pub fn draw_trajectory(
    chart: &mut PhaseChart,
    rollout: &crate::solver::rollout::Rollout,
    label: &str,
    what: &str,
) -> Result<()> {
    let err = |e| plot_error(what, e);
    let orange = RGBColor(255, 80, 40);
    let path: Vec<(f64, f64)> = rollout
        .samples
        .iter()
        .map(|p| (p.theta, p.theta_dot))
        .collect();
    chart
        .draw_series(std::iter::once(PathElement::new(
            path.clone(),
            BLACK.stroke_width(6),
        )))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            path,
            orange.stroke_width(3),
        )))
        .map_err(err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], orange.stroke_width(3)));
    Ok(())
}

/// A contour label: `text` on a white box centred at the state `at`, kept inside the plot.
pub fn draw_contour_label(
    root: &Area,
    pixels: &PhasePixels,
    at: (f64, f64),
    text: &str,
    what: &str,
) -> Result<()> {
    let err = |e| plot_error(what, e);
    let w = 9 * text.chars().count() as i32 + 6;
    let (px, py) = pixels.pixel(at.0, at.1);
    let px = px.clamp(pixels.x.start + w / 2, pixels.x.end - w / 2);
    root.draw(&Rectangle::new(
        [(px - w / 2, py - 9), (px + w / 2, py + 9)],
        WHITE.mix(0.85).filled(),
    ))
    .map_err(err)?;
    root.draw(&Text::new(
        text.to_string(),
        (px - w / 2 + 3, py - 8),
        (FONT, 14).into_font().color(&BLACK),
    ))
    .map_err(err)
}

/// `text` cut into lines of at most `width` characters at spaces.
pub fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines = vec![String::new()];
    for word in text.split_whitespace() {
        let last = lines.last_mut().expect("one line at least");
        if !last.is_empty() && last.chars().count() + 1 + word.chars().count() > width {
            lines.push(word.to_string());
        } else {
            if !last.is_empty() {
                last.push(' ');
            }
            last.push_str(word);
        }
    }
    lines
}
