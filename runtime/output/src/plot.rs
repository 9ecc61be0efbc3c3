//! PNG plots of traces (plotters, bitmap backend, a system TrueType font).

use anyhow::{Context, bail};
use plotters::prelude::*;
use std::path::Path;

/// Registers a sans-serif font from the system (once).
pub fn init_font() -> anyhow::Result<()> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let candidates = [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        ];
        let bytes = candidates
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or_else(|| {
                "no TrueType font found for the plots; install fonts-dejavu-core".to_string()
            })?;
        let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, leaked)
            .map_err(|_| "the font could not be registered".to_string())
    })
    .clone()
    .map_err(|e| anyhow::anyhow!(e))
}

/// A line: label, colour, points.
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// Colour.
    pub color: RGBColor,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
}

/// One panel: title, axis labels, lines.
pub struct Panel<'a> {
    /// Title.
    pub title: String,
    /// x label.
    pub x: &'a str,
    /// y label.
    pub y: &'a str,
    /// Lines.
    pub series: Vec<Series<'a>>,
}

/// Draws panels stacked vertically into a PNG.
pub fn stacked(path: &Path, width: u32, panel_height: u32, panels: &[Panel]) -> anyhow::Result<()> {
    init_font()?;
    if panels.is_empty() {
        bail!("nothing to plot");
    }
    let root =
        BitMapBackend::new(path, (width, panel_height * panels.len() as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for s in &panel.series {
            for &(x, y) in &s.points {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if !(x0.is_finite() && y0.is_finite()) {
            continue;
        }
        let pad = ((y1 - y0) * 0.08).max(1e-3);
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))
            .context("building a chart")?;
        chart
            .configure_mesh()
            .x_desc(panel.x)
            .y_desc(panel.y)
            .label_style(("sans-serif", 13))
            .draw()?;
        for s in &panel.series {
            let color = s.color;
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied(),
                    color.stroke_width(2),
                ))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::MiddleRight)?;
    }
    root.present().context("writing the PNG")?;
    Ok(())
}

/// Bars of one colour: legend, colour, (value, error) per category.
pub type BarGroup<'a> = (&'a str, RGBColor, Vec<(f64, f64)>);

/// A bar chart: one bar per category and group, with ± error bars.
/// `groups`: (legend, colour, (value, error) per category).
pub fn bars(
    path: &Path,
    title: &str,
    y: &str,
    categories: &[&str],
    groups: &[BarGroup],
) -> anyhow::Result<()> {
    init_font()?;
    let values = groups
        .iter()
        .flat_map(|g| g.2.iter().map(|(v, e)| [v - e, v + e]))
        .flatten()
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((0.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pad = ((hi - lo) * 0.1).max(1e-3);
    let root = BitMapBackend::new(path, (700, 450)).into_drawing_area();
    root.fill(&WHITE)?;
    let n = categories.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(32)
        .y_label_area_size(56)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), (lo - pad)..(hi + pad))
        .context("building a chart")?;
    let names: Vec<String> = categories.iter().map(|c| c.to_string()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 0.05 && i >= 0.0 {
                names.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y)
        .label_style(("sans-serif", 14))
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(-0.5, 0.0), (n as f64 - 0.5, 0.0)],
        BLACK.stroke_width(1),
    )))?;
    let width = 0.7 / groups.len().max(1) as f64;
    for (g, (label, color, vals)) in groups.iter().enumerate() {
        let color = *color;
        let offset = (g as f64 - (groups.len() as f64 - 1.0) / 2.0) * width;
        let bars = vals.iter().enumerate().filter(|(_, (v, _))| v.is_finite());
        chart
            .draw_series(bars.clone().map(|(i, (v, _))| {
                let x = i as f64 + offset;
                Rectangle::new(
                    [(x - 0.45 * width, 0.0), (x + 0.45 * width, *v)],
                    color.filled(),
                )
            }))?
            .label(*label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
        chart.draw_series(bars.filter(|(_, (_, e))| *e > 0.0).map(|(i, (v, e))| {
            ErrorBar::new_vertical(
                i as f64 + offset,
                v - e,
                *v,
                v + e,
                BLACK.stroke_width(1),
                8,
            )
        }))?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().context("writing the PNG")?;
    Ok(())
}

/// Draws the series' legend at `position`, in the style every plot of the
/// benches shares (a white box with a black border, 13 px labels).
pub fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> anyhow::Result<()>
where
    DB: DrawingBackend + 'a,
    DB::ErrorType: 'static,
    CT: CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

/// A trace CSV (header, then numbers) as columns by name.
pub fn read_csv(path: &Path) -> anyhow::Result<std::collections::BTreeMap<String, Vec<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .context("empty trace")?
        .split(',')
        .map(str::to_string)
        .collect();
    let mut cols: std::collections::BTreeMap<String, Vec<f64>> =
        header.iter().map(|h| (h.clone(), Vec::new())).collect();
    for line in lines {
        for (h, v) in header.iter().zip(line.split(',')) {
            if let (Some(c), Ok(x)) = (cols.get_mut(h), v.parse::<f64>()) {
                c.push(x);
            }
        }
    }
    Ok(cols)
}
