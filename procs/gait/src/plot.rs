//! PNG plot of a simulation (plotters, bitmap backend). Text uses a font compiled into the
//! binary (Noto Sans), so the plot renders the same on a machine without system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::cli::Simulation;
use crate::LEGS;

const FONT: &str = "sans-serif";
const LEG_COLOURS: [RGBColor; LEGS] = [
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];
const SWING: RGBColor = RGBColor(0x1f, 0x5f, 0xd0);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Only fails for bytes that are not a font; these are a known-good TTF.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR);
    });
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> core::ops::Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return -1.0..1.0;
    }
    let span = (hi - lo).max(1e-3);
    (lo - pad * span)..(hi + pad * span)
}

/// Draws the three panels into `path`.
pub(crate) fn draw(sim: &Simulation, path: &Path, leg: usize) -> Result<(), String> {
    register_font();
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let root = BitMapBackend::new(path, (1400, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let c = &sim.command;
    let mut title = format!(
        "{} gait, vx {:.3} m/s, vy {:.3} m/s, yaw rate {:.2} rad/s, height {:.3} m, dt {} s",
        sim.gait, c.vx, c.vy, c.yaw_rate, c.height, sim.dt
    );
    for sw in &sim.switches {
        title.push_str(&format!("; {} at {} s", sw.gait, sw.t));
    }
    let root = root.titled(&title, (FONT, 26)).map_err(|x| e(&x))?;
    let (top, bottom) = root.split_vertically(520);
    let (left, right) = top.split_horizontally(700);
    let mm = 1000.0;

    // (a) x–z path of one leg, stance black and swing blue (thesis fig. 6.8).
    {
        let pts: Vec<(f64, f64, bool)> = sim
            .steps
            .iter()
            .map(|(_, o)| (o.feet[leg].x * mm, o.feet[leg].z * mm, o.stance[leg]))
            .collect();
        let xr = range(pts.iter().map(|p| p.0), 0.1);
        let zr = range(pts.iter().map(|p| p.1), 0.15);
        let mut chart = ChartBuilder::on(&left)
            .caption(
                format!("leg {}: foot path in the x-z plane of S0", leg + 1),
                (FONT, 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(xr, zr)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("x [mm]")
            .y_desc("z [mm]")
            .label_style((FONT, 16))
            .draw()
            .map_err(|x| e(&x))?;
        let mut first = [true, true];
        for seg in pts.chunk_by(|a, b| a.2 == b.2) {
            let stance = seg[0].2;
            let colour = if stance { BLACK } else { SWING };
            let s = chart
                .draw_series(LineSeries::new(
                    seg.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(|x| e(&x))?;
            let k = usize::from(stance);
            if first[k] {
                first[k] = false;
                s.label(if stance {
                    "on the ground"
                } else {
                    "in the air"
                })
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            }
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|x| e(&x))?;
    }

    // (b) the feet seen from above.
    {
        let xr = range(
            sim.steps
                .iter()
                .flat_map(|(_, o)| o.feet.iter().map(|f| f.x * mm)),
            0.08,
        );
        let yr = range(
            sim.steps
                .iter()
                .flat_map(|(_, o)| o.feet.iter().map(|f| f.y * mm)),
            0.08,
        );
        let mut chart = ChartBuilder::on(&right)
            .caption("feet seen from above (S0)", (FONT, 22))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(yr.end..yr.start, xr)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc("y [mm] (left is left)")
            .y_desc("x [mm] (forward)")
            .label_style((FONT, 16))
            .draw()
            .map_err(|x| e(&x))?;
        for (i, &colour) in LEG_COLOURS.iter().enumerate() {
            chart
                .draw_series(LineSeries::new(
                    sim.steps
                        .iter()
                        .map(|(_, o)| (o.feet[i].y * mm, o.feet[i].x * mm)),
                    colour.stroke_width(1),
                ))
                .map_err(|x| e(&x))?;
            let d = sim.default_feet[i];
            chart
                .draw_series([Circle::new((d.y * mm, d.x * mm), 4, colour.filled())])
                .map_err(|x| e(&x))?
                .label(format!("leg {}", i + 1))
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, colour.filled()));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::MiddleMiddle)
            .draw()
            .map_err(|x| e(&x))?;
    }

    // (c) z over time, one strip per leg, stance black and swing blue (thesis fig. 6.11).
    {
        let t_end = sim.steps.last().map_or(1.0, |s| s.0);
        let (caption, strips) = bottom.split_vertically(40);
        caption
            .draw(&Text::new(
                "foot height z in S0 over time (black: on the ground, blue: in the air)",
                (330, 10),
                (FONT, 22),
            ))
            .map_err(|x| e(&x))?;
        let n = sim.steps.len().max(1);
        // Equal strips; the last one also carries the time axis.
        let axis = 40i32;
        let height = i32::try_from(strips.dim_in_pixel().1).unwrap_or(i32::MAX);
        let per = (height - axis) / LEGS as i32;
        let breaks: [i32; LEGS - 1] = core::array::from_fn(|k| (k as i32 + 1) * per);
        let rows = strips.split_by_breakpoints([] as [i32; 0], breaks);
        for (i, area) in rows.iter().enumerate() {
            let zr = range(sim.steps.iter().map(|(_, o)| o.feet[i].z * mm), 0.12);
            let last = i + 1 == LEGS;
            let mut chart = ChartBuilder::on(area)
                .margin_left(15)
                .margin_right(15)
                .x_label_area_size(if last { axis } else { 0 })
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_end, zr.clone())
                .map_err(|x| e(&x))?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(format!("leg {}", i + 1))
                .y_labels(3)
                .label_style((FONT, 14))
                .axis_desc_style((FONT, 16));
            if last {
                mesh.x_desc("t [s]");
            } else {
                mesh.disable_x_axis();
            }
            mesh.draw().map_err(|x| e(&x))?;
            // Scripted gait switches (the times they were asked for), grey.
            for sw in &sim.switches {
                chart
                    .draw_series(LineSeries::new(
                        [(sw.t, zr.start), (sw.t, zr.end)],
                        RGBColor(0x99, 0x99, 0x99).stroke_width(1),
                    ))
                    .map_err(|x| e(&x))?;
            }
            let pts: Vec<(f64, f64, bool)> = sim
                .steps
                .iter()
                .map(|(t, o)| (*t, o.feet[i].z * mm, o.stance[i]))
                .collect();
            // Segments share their end points so the curve has no gaps.
            let mut start = 0;
            while start < pts.len() {
                let stance = pts[start].2;
                let mut end = start;
                while end + 1 < pts.len() && pts[end + 1].2 == stance {
                    end += 1;
                }
                let colour = if stance { BLACK } else { SWING };
                let seg = &pts[start..(end + 2).min(n)];
                chart
                    .draw_series(LineSeries::new(
                        seg.iter().map(|p| (p.0, p.1)),
                        colour.stroke_width(2),
                    ))
                    .map_err(|x| e(&x))?;
                start = end + 1;
            }
        }
    }
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
