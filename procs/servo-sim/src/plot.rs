//! Step-response plots in the style of thesis fig. 2.7 and 2.8: position over time for one or
//! more gains, the target dashed, and the motor current below with the 2.5 A limit.
//!
//! Drawn with plotters' bitmap backend into a PNG. Text uses a font compiled into the binary
//! (Noto Sans from the `ttf-noto-sans` crate, registered with plotters' `ab_glyph` backend), so
//! the plot renders the same on a machine without system fonts. (While the workspace also
//! enables plotters' `ttf` feature, plotters prefers it and looks up system fonts instead.)

use std::path::Path;

use plotters::prelude::*;
use plotters::style::FontStyle;

const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // Fails only for bytes that are not a font; these are a known-good TTF.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR);
    });
}

use crate::step::StepResponse;

/// Errors of drawing a plot.
#[derive(Debug)]
#[non_exhaustive]
pub enum PlotError {
    /// Nothing to draw.
    Empty,
    /// plotters failed (file, encoder or font), as text.
    Draw(String),
}

impl core::fmt::Display for PlotError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Empty => write!(f, "no step response to plot"),
            Self::Draw(e) => write!(f, "plotting failed: {e}"),
        }
    }
}

impl std::error::Error for PlotError {}

fn draw_err<E: std::fmt::Display>(e: E) -> PlotError {
    PlotError::Draw(e.to_string())
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 114, 189),
    RGBColor(217, 83, 25),
    RGBColor(119, 172, 48),
    RGBColor(126, 47, 142),
    RGBColor(237, 177, 32),
    RGBColor(77, 190, 238),
];

/// Draws position (top) and current (bottom) against time for each response into `path`
/// (PNG, 1000 × 750 px). `limit_a` draws the current limit as a dashed line.
///
/// # Errors
/// [`PlotError`].
pub fn plot_steps(path: &Path, responses: &[StepResponse], limit_a: f64) -> Result<(), PlotError> {
    let first = responses.first().ok_or(PlotError::Empty)?;
    register_font();
    let t_end = responses
        .iter()
        .filter_map(|r| r.samples.last())
        .map(|s| s.t_s)
        .fold(0.0, f64::max)
        .max(1e-3);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut i_max: f64 = limit_a;
    for s in responses.iter().flat_map(|r| &r.samples) {
        lo = lo.min(s.position_deg).min(s.target_deg);
        hi = hi.max(s.position_deg).max(s.target_deg);
        i_max = i_max.max(s.current_a);
    }
    let pad = ((hi - lo) * 0.08).max(1.0);
    let (lo, hi) = (lo - pad, hi + pad);

    let root = BitMapBackend::new(path, (1000, 750)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let (top, bottom) = root.split_vertically(450);

    let mut pos = ChartBuilder::on(&top)
        .caption("Step response: position", (FONT, 22))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t_end, lo..hi)
        .map_err(draw_err)?;
    pos.configure_mesh()
        .x_desc("t [s]")
        .y_desc("angle [deg]")
        .draw()
        .map_err(draw_err)?;
    let target = first.samples.first().map_or(0.0, |s| s.target_deg);
    pos.draw_series(DashedLineSeries::new(
        [(0.0, target), (t_end, target)],
        6,
        4,
        BLACK.stroke_width(1),
    ))
    .map_err(draw_err)?
    .label("target")
    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    for (k, r) in responses.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        let label = format!(
            "K_P = {}{}",
            r.gains.kp,
            if r.tripped {
                " (protection tripped)"
            } else {
                ""
            }
        );
        pos.draw_series(LineSeries::new(
            r.samples.iter().map(|s| (s.t_s, s.position_deg)),
            c.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label(label)
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    pos.configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)?;

    let mut cur = ChartBuilder::on(&bottom)
        .caption("motor current", (FONT, 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t_end, 0.0..i_max * 1.1)
        .map_err(draw_err)?;
    cur.configure_mesh()
        .x_desc("t [s]")
        .y_desc("|i| [A]")
        .draw()
        .map_err(draw_err)?;
    cur.draw_series(DashedLineSeries::new(
        [(0.0, limit_a), (t_end, limit_a)],
        6,
        4,
        RED.stroke_width(1),
    ))
    .map_err(draw_err)?;
    for (k, r) in responses.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        cur.draw_series(LineSeries::new(
            r.samples.iter().map(|s| (s.t_s, s.current_a)),
            c.stroke_width(2),
        ))
        .map_err(draw_err)?;
    }
    root.present().map_err(draw_err)?;
    Ok(())
}
