//! `tonus plot FILE.mcap`: desired against estimated user torque (force) and the
//! joint's position over time, with swaps and faults marked (the layout of
//! the task-trainer paper's Fig. 7), for one joint (`--joint NAME`, default
//! the first).

use anyhow::{Context, bail};
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use tonus_recorder::reader::Recording;

/// What a recording holds for the plot, for one joint.
#[derive(Debug, Default)]
pub struct Traces {
    /// (time s, desired torque or force).
    pub desired: Vec<(f64, f64)>,
    /// (time s, estimated user torque or force).
    pub estimated: Vec<(f64, f64)>,
    /// (time s, position in rad or m).
    pub position: Vec<(f64, f64)>,
    /// (time s, kind, behaviour or detail).
    pub events: Vec<(f64, String, String)>,
    /// The joint is prismatic (m, N) rather than revolute (rad, N·m).
    pub prismatic: bool,
    /// Session name from the metadata.
    pub session: String,
    /// The joint plotted.
    pub joint: String,
    /// The file ends before its footer (cut short, or still being written).
    pub unfinished: bool,
}

/// Reads the channels the plot needs.
pub fn read(path: &Path, joint: Option<&str>) -> anyhow::Result<Traces> {
    let rec = Recording::open(path)?;
    let meta = rec.metadata()?;
    let list = |record: &str, key: &str| -> Vec<String> {
        meta.get(record)
            .and_then(|m| m.get(key))
            .map(|v| v.split(',').map(str::to_string).collect())
            .unwrap_or_default()
    };
    let (names, kinds) = (list("profile", "joints"), list("profile", "joint_kinds"));
    let j = match joint {
        None => 0,
        Some(name) => names.iter().position(|n| n == name).with_context(|| {
            format!(
                "{} has no joint {name:?}; its joints are {}",
                path.display(),
                names.join(", ")
            )
        })?,
    };
    let mut t = Traces {
        unfinished: rec.unfinished(),
        joint: names.get(j).cloned().unwrap_or_default(),
        prismatic: kinds.get(j).is_some_and(|k| k == "prismatic"),
        session: meta
            .get("session")
            .and_then(|m| m.get("name"))
            .cloned()
            .unwrap_or_default(),
        ..Traces::default()
    };
    let at = |v: &serde_json::Value, key: &str| v[key].get(j).and_then(serde_json::Value::as_f64);
    rec.each(&["/command", "/state", "/events"], |topic, v, log_time| {
        let time = v["time_s"].as_f64().unwrap_or(log_time as f64 * 1e-9);
        match topic {
            "/command" => {
                if let (Some(d), Some(e)) = (at(v, "desired_effort"), at(v, "estimated_effort")) {
                    t.desired.push((time, d));
                    t.estimated.push((time, e));
                }
            }
            "/state" => {
                if let Some(p) = at(v, "position") {
                    t.position.push((time, p));
                }
            }
            _ => {
                let kind = v["kind"].as_str().unwrap_or("event").to_string();
                let what = v["behaviour"]
                    .as_str()
                    .filter(|b| !b.is_empty())
                    .or(v["detail"].as_str())
                    .unwrap_or("")
                    .to_string();
                t.events.push((time, kind, what));
            }
        }
    })?;
    if t.desired.is_empty() && t.position.is_empty() {
        bail!("{} holds no /command or /state messages", path.display());
    }
    Ok(t)
}

impl Traces {
    /// The plotted joint's kind (its units).
    fn kind(&self) -> tonus_device::JointKind {
        if self.prismatic {
            tonus_device::JointKind::Prismatic
        } else {
            tonus_device::JointKind::Revolute
        }
    }
}

/// Draws the two panels into `out`.
pub fn draw(t: &Traces, title: &str, out: &Path) -> anyhow::Result<()> {
    tonus_output::plot::init_font()?;
    let (pos_scale, pos_unit) = if t.prismatic {
        (1000.0, "mm")
    } else {
        (180.0 / std::f64::consts::PI, "deg")
    };
    let units = t.kind().units();
    let (effort_unit, effort_word) = (units.effort, units.effort_word);
    let root = BitMapBackend::new(out, (1100, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(380);
    let span = |pts: &[&[(f64, f64)]]| {
        pts.iter()
            .flat_map(|p| p.iter())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(_, y)| {
                (a.min(y), b.max(y))
            })
    };
    let t_end = t
        .position
        .last()
        .or(t.desired.last())
        .map_or(1.0, |p| p.0)
        .max(1e-3);
    let marks =
        |chart: &mut ChartContext<_, Cartesian2d<_, _>>, lo: f64, hi: f64| -> anyhow::Result<()> {
            for (time, kind, what) in &t.events {
                let color = match kind.as_str() {
                    "swap_asked" => RGBColor(150, 150, 150),
                    "took_over" | "started" => RGBColor(44, 160, 44),
                    _ => RGBColor(214, 39, 40),
                };
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(*time, lo), (*time, hi)],
                    color.stroke_width(1),
                )))?;
                if kind != "swap_asked" {
                    chart.draw_series(std::iter::once(Text::new(
                        format!("{kind} {what}"),
                        (*time, hi),
                        ("sans-serif", 12).into_font().color(&color),
                    )))?;
                }
            }
            Ok(())
        };
    let (lo, hi) = span(&[&t.desired, &t.estimated]);
    let pad = ((hi - lo) * 0.15).max(1e-3);
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .y_desc(format!("user {effort_word} ({effort_unit})"))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (label, color, pts) in [
        ("desired", RGBColor(31, 119, 180), &t.desired),
        ("estimated", RGBColor(255, 127, 14), &t.estimated),
    ] {
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    marks(&mut chart, lo - pad, hi + pad * 0.5)?;
    tonus_output::plot::legend(&mut chart, SeriesLabelPosition::LowerRight)?;

    let position: Vec<(f64, f64)> = t
        .position
        .iter()
        .map(|&(x, y)| (x, y * pos_scale))
        .collect();
    let (lo, hi) = span(&[&position]);
    let pad = ((hi - lo) * 0.1).max(1e-3);
    let mut chart = ChartBuilder::on(&bottom)
        .margin(8)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(format!("position ({pos_unit})"))
        .label_style(("sans-serif", 13))
        .draw()?;
    chart.draw_series(LineSeries::new(position, BLACK.stroke_width(2)))?;
    marks(&mut chart, lo - pad, hi + pad)?;
    root.present().context("writing the PNG")?;
    Ok(())
}

/// `tonus plot FILE [-o OUT]`.
pub fn run(file: &Path, out: Option<PathBuf>, joint: Option<&str>) -> anyhow::Result<ExitCode> {
    let traces = read(file, joint)?;
    let out = out.unwrap_or_else(|| file.with_extension("png"));
    let title = format!(
        "{}: desired and estimated user {}, position{}",
        if traces.session.is_empty() {
            file.display().to_string()
        } else {
            format!("session {}", traces.session)
        },
        traces.kind().units().effort_word,
        if traces.joint.is_empty() {
            String::new()
        } else {
            format!(" ({})", traces.joint)
        }
    );
    // The file first, so a folder that is not there is said plainly.
    std::fs::File::create(&out).with_context(|| format!("writing {}", out.display()))?;
    draw(&traces, &title, &out).with_context(|| format!("writing {}", out.display()))?;
    if traces.unfinished {
        eprintln!(
            "warning: {} ends before its footer: the recording was cut short (or is still \
             being written); the plot shows what it holds",
            file.display()
        );
    }
    println!(
        "{}: {} commands, {} states, {} events",
        out.display(),
        traces.desired.len(),
        traces.position.len(),
        traces.events.len()
    );
    Ok(ExitCode::SUCCESS)
}
