//! `plan.gif`: the palm and the block moving for a plan, a few family members side by side, in
//! slow motion with a time stamp. Every panel is drawn at the same scale.

use super::family::{
    block_corners, equal_ranges, knot_at, members_coincide, FamilyFigure, COLOURS,
};
use super::{plot_error, FONT};
use crate::error::Result;
use glam::DVec2;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

/// Pixel size of one panel.
const PANEL: (u32, u32) = (380, 420);
/// Pixel size of the inset with the palm's whole path.
const INSET: (i32, i32) = (120, 90);
/// The view follows the pivot: this many `l + w` wide.
const VIEW_SPAN: f64 = 3.0;
/// Height of the strip with the time stamp, pixels.
const HEADER: u32 = 44;
/// At most this many frames (the frame rate drops to fit).
pub const MAX_FRAMES: usize = 400;

/// What to animate: the family figure's contents, and how to play it.
pub struct Animation<'a> {
    /// The plan, its family and their checks.
    pub figure: FamilyFigure<'a>,
    /// Members side by side (at most).
    pub panels: usize,
    /// Seconds of GIF per second of plan.
    pub slowdown: f64,
    /// Frames per second.
    pub fps: u32,
}

/// The encoded GIF and what is in it.
pub struct Gif {
    /// The file's bytes.
    pub bytes: Vec<u8>,
    /// Frames.
    pub frames: usize,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    /// Indices of the members shown.
    pub members_shown: Vec<usize>,
    /// Frames per second of the GIF as played: the rate asked for, or less where the frames
    /// were capped at [`MAX_FRAMES`].
    pub fps: f64,
}

/// Renders the animation.
pub fn render(a: &Animation) -> Result<Gif> {
    let what = "plan.gif";
    let err = |e: String| plot_error(what, e);
    super::register_font();
    if a.figure.members.is_empty() {
        return no_plan();
    }
    // Distinct members, spread over the family.
    let n = a.figure.members.len();
    let shown: Vec<usize> = if members_coincide(a.figure.members) {
        vec![0]
    } else {
        let k = a.panels.min(n);
        let mut v: Vec<usize> = (0..k)
            .map(|i| if k == 1 { 0 } else { i * (n - 1) / (k - 1) })
            .collect();
        v.dedup();
        v
    };
    let (width, height) = (PANEL.0 * shown.len() as u32, PANEL.1 + HEADER);
    let duration = a.figure.plan.duration();
    let mut frames = (duration * a.slowdown * a.fps as f64).ceil() as usize + 1;
    let mut frame_dt = 1.0 / (a.fps as f64 * a.slowdown);
    if frames > MAX_FRAMES {
        frames = MAX_FRAMES;
        frame_dt = duration / (MAX_FRAMES - 1) as f64;
    }
    let delay_ms = (frame_dt * a.slowdown * 1000.0).round().max(20.0) as u32;

    // The inset of each panel: the member's whole palm path, at one scale for every panel (the
    // widest member's), each centred on its own member.
    let l = a.figure.scenario.block.length;
    let ranges: Vec<_> = shown
        .iter()
        .map(|&i| {
            let m = &a.figure.members[i];
            let path = m
                .knots
                .iter()
                .step_by(m.knots.len().div_ceil(300).max(1))
                .map(|k| k.palm);
            equal_ranges(path, INSET.0 as f64, INSET.1 as f64 - 14.0, 0.5 * l)
        })
        .collect();
    let widest = ranges
        .iter()
        .map(|(x, _)| x.end - x.start)
        .fold(0.0, f64::max);
    let ranges: Vec<_> = ranges
        .into_iter()
        .map(|(x, y)| {
            let grow = |r: std::ops::Range<f64>, span: f64| {
                let c = 0.5 * (r.start + r.end);
                c - 0.5 * span..c + 0.5 * span
            };
            let ratio = (y.end - y.start) / (x.end - x.start);
            (grow(x, widest), grow(y, widest * ratio))
        })
        .collect();

    let mut bytes = Vec::new();
    {
        use image::codecs::gif::{GifEncoder, Repeat};
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, 20);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|e| err(e.to_string()))?;
        let mut rgb = vec![255u8; (width * height * 3) as usize];
        for frame in 0..frames {
            let t = (frame as f64 * frame_dt).min(duration);
            rgb.fill(255);
            {
                let root =
                    BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
                let (header, body) = root.split_vertically(HEADER);
                header
                    .draw(&Text::new(
                        format!(
                            "t = {:6.1} ms of {:.1} ms   ({}× slow motion; same θ(t), {} palm motion{}; the view follows the pivot, m)",
                            t * 1e3,
                            duration * 1e3,
                            super::short(a.slowdown),
                            shown.len(),
                            if shown.len() == 1 { "" } else { "s" }
                        ),
                        (12, 12),
                        (FONT, 18).into_font().color(&BLACK),
                    ))
                    .map_err(|e| err(e.to_string()))?;
                let panels = body.split_evenly((1, shown.len()));
                for ((panel, &i), (xr, yr)) in panels.iter().zip(&shown).zip(&ranges) {
                    draw_panel(a, panel, i, t, xr.clone(), yr.clone())
                        .map_err(|e| err(e.to_string()))?;
                }
                root.present().map_err(|e| err(e.to_string()))?;
            }
            let rgba = image::RgbaImage::from_fn(width, height, |x, y| {
                let k = ((y * width + x) * 3) as usize;
                image::Rgba([rgb[k], rgb[k + 1], rgb[k + 2], 255])
            });
            // Hold the last frame for a second before the loop restarts.
            let ms = if frame + 1 == frames { 1000 } else { delay_ms };
            let delay = image::Delay::from_numer_denom_ms(ms, 1);
            encoder
                .encode_frame(image::Frame::from_parts(rgba, 0, 0, delay))
                .map_err(|e| err(e.to_string()))?;
        }
    }
    Ok(Gif {
        bytes,
        frames,
        width,
        height,
        members_shown: shown,
        fps: 1000.0 / delay_ms as f64,
    })
}

/// One frame saying there is nothing to animate.
fn no_plan() -> Result<Gif> {
    let what = "plan.gif";
    let (width, height) = (900u32, 120u32);
    let png = super::render_png(what, width, height, |root| {
        root.draw(&Text::new(
            "No plan: the goal cannot be reached from the start while keeping rolling contact",
            (20, 50),
            (FONT, 18).into_font().color(&BLACK),
        ))
        .map_err(|e| plot_error(what, e))
    })?;
    let image = image::load_from_memory(&png).map_err(|e| plot_error(what, e))?;
    let mut bytes = Vec::new();
    {
        let mut encoder = image::codecs::gif::GifEncoder::new(&mut bytes);
        encoder
            .encode_frame(image::Frame::new(image.to_rgba8()))
            .map_err(|e| plot_error(what, e))?;
    }
    Ok(Gif {
        bytes,
        frames: 1,
        width,
        height,
        members_shown: Vec::new(),
        fps: 1.0,
    })
}

///
/// Long for a reason: a panel is drawn top to bottom in one place, so its layout reads in order.
fn draw_panel(
    a: &Animation,
    panel: &super::Area,
    index: usize,
    t: f64,
    xr: std::ops::Range<f64>,
    yr: std::ops::Range<f64>,
) -> std::result::Result<(), String> {
    let m = &a.figure.members[index];
    let colour = COLOURS[index % COLOURS.len()];
    let check = &a.figure.checks[index];
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let now = knot_at(m, t);
    // A window of fixed size that follows the pivot (palm low in it, the block above), so the
    // block is drawn large at any duration; the grid lines move as the palm does.
    let (l, w) = (
        a.figure.scenario.block.length,
        a.figure.scenario.block.width,
    );
    let span = VIEW_SPAN * (l + w);
    let aspect = (PANEL.1 as f64 - 80.0) / (PANEL.0 as f64 - 70.0);
    let (view_x, view_y) = (
        now.pivot.x - 0.5 * span..now.pivot.x + 0.5 * span,
        now.pivot.y - 0.3 * span * aspect..now.pivot.y + 0.7 * span * aspect,
    );
    let mut chart = ChartBuilder::on(panel)
        .caption(
            format!(
                "{index}: {} ({})",
                m.name,
                if check.passed { "passes" } else { "FAILS" }
            ),
            (FONT, 16),
        )
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(view_x, view_y)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_labels(4)
        .y_labels(5)
        .label_style((FONT, 12))
        .draw()
        .map_err(|x| e(&x))?;
    let step = m.knots.len().div_ceil(1500).max(1);
    let trail = |f: &dyn Fn(&crate::model::tipping::family::Knot) -> DVec2| -> Vec<(f64, f64)> {
        m.knots
            .iter()
            .step_by(step)
            .take_while(|k| k.t <= t)
            .chain(std::iter::once(now))
            .map(|k| {
                let p = f(k);
                (p.x, p.y)
            })
            .collect()
    };
    // In the moving view, only the recent part of a trail that lies inside it (the backend
    // would pin the rest to the frame's edge).
    let (x0, x1) = (now.pivot.x - 0.5 * span, now.pivot.x + 0.5 * span);
    let (y0, y1) = (
        now.pivot.y - 0.3 * span * aspect,
        now.pivot.y + 0.7 * span * aspect,
    );
    let in_view = |points: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        let inside = |p: &(f64, f64)| p.0 >= x0 && p.0 <= x1 && p.1 >= y0 && p.1 <= y1;
        let keep = points.iter().rev().take_while(|p| inside(p)).count();
        points[points.len() - keep..].to_vec()
    };
    chart
        .draw_series(std::iter::once(PathElement::new(
            in_view(trail(&|k| k.palm)),
            colour.mix(0.6).stroke_width(2),
        )))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(std::iter::once(DashedPathElement::new(
            in_view(trail(&|k| k.centre(a.figure.model))),
            5,
            4,
            colour.mix(0.8).stroke_width(1),
        )))
        .map_err(|x| e(&x))?;
    let half = 0.5 * super::family::PALM_LENGTHS * a.figure.scenario.block.length;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [
                (now.palm.x - half, now.palm.y),
                (
                    now.palm.x + half,
                    now.palm.y - 0.12 * a.figure.scenario.block.length,
                ),
            ],
            RGBColor(90, 90, 90).filled(),
        )))
        .map_err(|x| e(&x))?;
    let corners = block_corners(a.figure.scenario, now);
    super::family::draw_block(
        &mut chart,
        &corners,
        colour.mix(0.55).filled(),
        BLACK.stroke_width(2),
    )
    .map_err(|x| e(&x))?;
    let c = now.centre(a.figure.model);
    chart
        .draw_series([
            Circle::new((c.x, c.y), 3, BLACK.filled()),
            Circle::new((now.pivot.x, now.pivot.y), 4, RED.filled()),
        ])
        .map_err(|x| e(&x))?;

    // The inset: the palm's whole path, where it is now.
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let (px, py) = (xs.end, ys.start);
    let (bx, by) = panel.get_base_pixel();
    let corner = (px - bx - INSET.0 - 6, py - by + 6);
    let inset = panel
        .clone()
        .shrink(corner, (INSET.0 as u32, INSET.1 as u32));
    inset.fill(&WHITE.mix(0.85)).map_err(|x| e(&x))?;
    let mut small = ChartBuilder::on(&inset)
        .build_cartesian_2d(xr, yr)
        .map_err(|x| e(&x))?;
    inset
        .draw(&Text::new(
            "the palm's whole path",
            (4, 3),
            (FONT, 11).into_font().color(&BLACK),
        ))
        .map_err(|x| e(&x))?;
    let whole: Vec<(f64, f64)> = m
        .knots
        .iter()
        .step_by(step)
        .map(|k| (k.palm.x, k.palm.y))
        .collect();
    small
        .draw_series(std::iter::once(PathElement::new(
            whole,
            RGBColor(170, 170, 170).stroke_width(1),
        )))
        .map_err(|x| e(&x))?;
    small
        .draw_series(std::iter::once(PathElement::new(
            trail(&|k| k.palm),
            colour.stroke_width(2),
        )))
        .map_err(|x| e(&x))?;
    small
        .draw_series(std::iter::once(Circle::new(
            (now.palm.x, now.palm.y),
            3,
            RED.filled(),
        )))
        .map_err(|x| e(&x))?;
    inset
        .draw(&Rectangle::new(
            [(0, 0), (INSET.0 - 1, INSET.1 - 1)],
            BLACK.stroke_width(1),
        ))
        .map_err(|x| e(&x))?;
    Ok(())
}
