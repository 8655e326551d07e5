//! Charts as PNG bytes: training loss curves (the paper's Figure 8), success-rate bars with
//! error bars (Figure 9), and success against severity with interval bands (sweeps). Drawn
//! with `plotters` into an RGB buffer and encoded with `image`;
//! text uses the DejaVu Sans font shipped in `assets/` (registered once, no system fonts).

use plotters::prelude::*;
use std::sync::Once;

const FONT: &str = "deadstick-sans";
static REGISTER: Once = Once::new();

fn font() {
    REGISTER.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/DejaVuSans.ttf");
        // The font is compiled in and valid; a failure would only lose text, not the chart.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, bytes);
    });
}

fn encode(buf: Vec<u8>, w: u32, h: u32) -> Result<Vec<u8>, String> {
    let img = image::RgbImage::from_raw(w, h, buf).ok_or("chart buffer has the wrong size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)
        .map_err(|e| format!("cannot encode the chart: {e}"))?;
    Ok(out.into_inner())
}

/// One model's loss history: (name, [(step, train, validation)]).
pub type LossSeries = (String, Vec<(u64, f32, f32)>);

/// Train and validation loss against step, one panel per model (log-scale losses).
/// `series`: (model name, [(step, train, validation)]).
pub fn loss_curves(series: &[LossSeries]) -> Result<Vec<u8>, String> {
    font();
    let panels = series.len().max(1) as u32;
    let (w, h) = (420 * panels, 360u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let areas = root.split_evenly((1, panels as usize));
        for (area, (name, hist)) in areas.iter().zip(series) {
            let max_step = hist.iter().map(|r| r.0).max().unwrap_or(1).max(1);
            let vals = hist
                .iter()
                .flat_map(|r| [r.1, r.2])
                .filter(|v| v.is_finite() && *v > 0.0);
            // At least a factor of 4 between the ends, so the log axis always has labels.
            let lo = vals.clone().fold(f32::INFINITY, f32::min).min(1.0) * 0.5;
            let hi = vals.fold(0f32, f32::max).max(lo * 4.0) * 2.0;
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{name} loss"), (FONT, 18))
                .margin(10)
                .x_label_area_size(32)
                .y_label_area_size(56)
                .build_cartesian_2d(0u64..max_step, (lo..hi).log_scale())
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("step")
                .y_desc("MSE (standardised)")
                .label_style((FONT, 12))
                .draw()
                .map_err(|e| e.to_string())?;
            for (label, col, pick) in [("train", BLUE, 1usize), ("validation", RED, 2)] {
                let pts = hist
                    .iter()
                    .map(|r| (r.0, if pick == 1 { r.1 } else { r.2 }.max(lo)));
                chart
                    .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                    .map_err(|e| e.to_string())?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 16, y)], col.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .label_font((FONT, 12))
                .border_style(BLACK)
                .background_style(WHITE.mix(0.8))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    encode(buf, w, h)
}

/// One bar of a grouped bar chart: its group (condition), its series (controller), the value
/// and an error interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Bar {
    /// Group on the x axis.
    pub group: String,
    /// Series (colour).
    pub series: String,
    /// Bar height.
    pub value: f64,
    /// Error bar low end.
    pub lo: f64,
    /// Error bar high end.
    pub hi: f64,
}

/// A grouped bar chart with error bars, values in [0, 1] (success rates).
pub fn bar_chart(title: &str, y_label: &str, bars: &[Bar]) -> Result<Vec<u8>, String> {
    font();
    let mut groups: Vec<&str> = Vec::new();
    let mut series: Vec<&str> = Vec::new();
    for b in bars {
        if !groups.contains(&b.group.as_str()) {
            groups.push(&b.group);
        }
        if !series.contains(&b.series.as_str()) {
            series.push(&b.series);
        }
    }
    let (w, h) = ((160 * groups.len().max(1) as u32 + 200).max(640), 420u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let ng = groups.len().max(1) as f64;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..ng, 0f64..1.05)
            .map_err(|e| e.to_string())?;
        let names = groups.iter().map(|g| g.to_string()).collect::<Vec<_>>();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(groups.len().max(1) * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - x.floor() - 0.5).abs() < 1e-6 && i < names.len() {
                    names[i].clone()
                } else {
                    String::new()
                }
            })
            .y_desc(y_label)
            .label_style((FONT, 12))
            .draw()
            .map_err(|e| e.to_string())?;
        let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        let ns = series.len().max(1) as f64;
        let width = 0.8 / ns;
        for (si, s) in series.iter().enumerate() {
            let col = palette[si % palette.len()];
            let mine: Vec<&Bar> = bars.iter().filter(|b| b.series == *s).collect();
            let rects = mine.iter().map(|b| {
                let gi = groups.iter().position(|g| *g == b.group).unwrap_or(0) as f64;
                let x0 = gi + 0.1 + si as f64 * width;
                Rectangle::new(
                    [(x0, 0.0), (x0 + width * 0.9, b.value)],
                    col.mix(0.7).filled(),
                )
            });
            chart
                .draw_series(rects)
                .map_err(|e| e.to_string())?
                .label(*s)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], col.filled()));
            let whiskers = mine.iter().map(|b| {
                let gi = groups.iter().position(|g| *g == b.group).unwrap_or(0) as f64;
                let xc = gi + 0.1 + si as f64 * width + width * 0.45;
                PathElement::new([(xc, b.lo), (xc, b.hi)], BLACK.stroke_width(2))
            });
            chart.draw_series(whiskers).map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FONT, 12))
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    encode(buf, w, h)
}

/// One line of a curve chart: its name and (x, y, band low, band high) points.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    /// Legend name.
    pub name: String,
    /// Points in x order.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Lines with shaded interval bands, y in [0, 1] (success against severity).
pub fn curve_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    curves: &[Curve],
) -> Result<Vec<u8>, String> {
    font();
    let xs = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let lo = xs.clone().fold(f64::INFINITY, f64::min);
    let hi = xs.fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    };
    let pad = 0.03 * (hi - lo);
    let (w, h) = (720u32, 440u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0f64..1.05)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 12))
            .draw()
            .map_err(|e| e.to_string())?;
        let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (i, c) in curves.iter().enumerate() {
            let col = palette[i % palette.len()];
            let band: Vec<(f64, f64)> = c
                .points
                .iter()
                .map(|p| (p.0, p.3))
                .chain(c.points.iter().rev().map(|p| (p.0, p.2)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, col.mix(0.15).filled())))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|p| (p.0, p.1)),
                    col.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(c.name.as_str())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], col.stroke_width(2)));
            chart
                .draw_series(
                    c.points
                        .iter()
                        .map(|p| Circle::new((p.0, p.1), 3, col.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .label_font((FONT, 12))
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    encode(buf, w, h)
}
