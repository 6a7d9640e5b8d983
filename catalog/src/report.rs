//! The data-quality report: one self-contained HTML page (no network, plots as inline SVG
//! drawn with plotters) with the sessions table, each metric's histogram against its
//! threshold, the share of recorded time that passed, and per-session plots of the base path,
//! the chest-relative hand path and the gripper.

use std::fmt::Write as _;

use plotters::prelude::*;
use polars::prelude::*;

use std::collections::HashMap;

use crate::catalog::{At, Catalog};
use crate::records::SessionRecord;
use crate::{Error, Result};

/// A quality threshold to draw on its metric's histogram.
#[derive(Debug, Clone, PartialEq)]
pub struct Threshold {
    /// The `sessions` column, e.g. `anchor_rms_mm_hand`.
    pub column: String,
    /// Its unit, as printed (empty for a count).
    pub unit: &'static str,
    /// The limit.
    pub limit: f64,
    /// Whether values above (true) or below (false) the limit fail.
    pub upper: bool,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn plot_err(e: impl std::fmt::Display) -> Error {
    Error::Report {
        reason: e.to_string(),
    }
}

fn f64s(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    df.column(name)
        .ok()
        .and_then(|c| c.cast(&DataType::Float64).ok())
        .and_then(|c| c.f64().ok().map(|ca| ca.iter().collect()))
        .unwrap_or_default()
}

fn strs(df: &DataFrame, name: &str) -> Vec<String> {
    df.column(name)
        .ok()
        .and_then(|c| {
            c.str().ok().map(|ca| {
                ca.iter()
                    .map(|s| s.unwrap_or_default().to_owned())
                    .collect()
            })
        })
        .unwrap_or_default()
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

/// A histogram of a metric with its threshold as a red line.
fn histogram_svg(title: &str, values: &[f64], threshold: Option<&Threshold>) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (360, 220)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (mut lo, mut hi) = range(values.iter().copied().chain(threshold.map(|t| t.limit)));
        let pad = (hi - lo) * 0.05;
        lo -= pad;
        hi += pad;
        let bins = 20usize;
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![0u32; bins];
        for v in values.iter().filter(|v| v.is_finite()) {
            counts[(((v - lo) / width) as usize).min(bins - 1)] += 1;
        }
        let top = counts.iter().copied().max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 14))
            .margin(6)
            .x_label_area_size(24)
            .y_label_area_size(30)
            .build_cartesian_2d(lo..hi, 0u32..top + 1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_labels(5)
            .y_labels(4)
            .draw()
            .map_err(plot_err)?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let x0 = lo + i as f64 * width;
                Rectangle::new([(x0, 0), (x0 + width * 0.92, c)], BLUE.mix(0.6).filled())
            }))
            .map_err(plot_err)?;
        if let Some(t) = threshold {
            chart
                .draw_series(LineSeries::new(
                    [(t.limit, 0), (t.limit, top + 1)],
                    RED.stroke_width(2),
                ))
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// A named polyline and its colour.
type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

/// A line plot of one or more series over a shared x.
fn lines_svg(title: &str, series: &[Series], equal_aspect: bool) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (300, 220)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (mut x0, mut x1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
        let (mut y0, mut y1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
        if equal_aspect {
            let span = (x1 - x0).max(y1 - y0) * 0.55;
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            (x0, x1, y0, y1) = (cx - span, cx + span, cy - span, cy + span);
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 13))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(34)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_labels(4)
            .y_labels(4)
            .draw()
            .map_err(plot_err)?;
        for (name, points, color) in series {
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(plot_err)?
                .label(*name)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 12, y)], color.stroke_width(2))
                });
        }
        if series.len() > 1 {
            chart
                .configure_series_labels()
                .border_style(BLACK.mix(0.3))
                .background_style(WHITE.mix(0.8))
                .draw()
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Builds the report of the catalog as of `at`: a summary, the sessions table, each checked
/// metric's histogram against its threshold, and each session's plots.
pub fn report(catalog: &Catalog, at: &At, thresholds: &[Threshold]) -> Result<String> {
    let mut sessions = catalog.session_records(at)?;
    sessions.sort_by(|a, b| (&a.task, &a.source).cmp(&(&b.task, &b.source)));
    let frames = catalog.frames(at, None, false)?;
    let mut html = summary(catalog, at, &sessions);
    html.push_str(&sessions_table(&sessions, &frames));
    html.push_str(&histograms(&sessions, thresholds)?);
    html.push_str(&session_plots(catalog, &sessions, &frames)?);
    html.push_str("</body></html>\n");
    Ok(html)
}

fn verdict(accepted: bool) -> (&'static str, &'static str) {
    if accepted {
        ("ok", "pass")
    } else {
        ("bad", "fail")
    }
}

/// The page head and the summary line: sessions, verdicts, the share of time that passed.
fn summary(catalog: &Catalog, at: &At, sessions: &[SessionRecord]) -> String {
    let total: f64 = sessions.iter().map(|s| s.duration_s()).sum();
    let passed: f64 = sessions
        .iter()
        .filter(|s| s.accepted)
        .map(|s| s.duration_s())
        .sum();
    let accepted = sessions.iter().filter(|s| s.accepted).count();
    let mut html = String::new();
    let _ = write!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>Mobile UMI data quality</title><style>\
         body{{font-family:sans-serif;margin:24px;color:#222}} table{{border-collapse:collapse;font-size:13px}} \
         td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left}} .ok{{color:#080;font-weight:bold}} .bad{{color:#b00;font-weight:bold}} \
         .grid{{display:flex;flex-wrap:wrap;gap:8px}} h3{{margin-bottom:4px}}</style></head><body>\
         <h1>Mobile UMI — data quality</h1><p>Catalog <code>{}</code>, {}.</p>\
         <p><b>{}</b> sessions, <b>{accepted}</b> accepted, <b>{}</b> rejected; <b>{:.1} %</b> of {:.1} s of recorded time passed.</p>",
        esc(&catalog.root().display().to_string()),
        match at {
            At::Latest => "newest versions".to_string(),
            At::Snapshot(s) => format!("snapshot <code>{}</code>", esc(s)),
        },
        sessions.len(),
        sessions.len() - accepted,
        if total > 0.0 {
            100.0 * passed / total
        } else {
            0.0
        },
        total
    );
    html
}

/// One row per session: id, task, verdict, length, frames, reasons, source.
fn sessions_table(sessions: &[SessionRecord], frames: &DataFrame) -> String {
    let mut n_frames: HashMap<String, usize> = HashMap::new();
    for id in strs(frames, "session_id") {
        *n_frames.entry(id).or_default() += 1;
    }
    let mut html = String::from(
        "<h2>Sessions</h2><table><tr><th>session</th><th>task</th><th>verdict</th><th>s</th><th>frames</th><th>reasons</th><th>source</th></tr>",
    );
    for s in sessions {
        let (class, word) = verdict(s.accepted);
        let _ = write!(
            html,
            "<tr><td><code>{}</code></td><td>{}</td><td class=\"{class}\">{word}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&s.session_id),
            esc(&s.task),
            s.duration_s(),
            n_frames.get(&s.session_id).copied().unwrap_or(0),
            esc(&s.reject_reasons.join(", ")),
            esc(&s.source)
        );
    }
    html.push_str("</table>");
    html
}

/// Each thresholded metric's histogram over the sessions (a metric no session has is left
/// out).
fn histograms(sessions: &[SessionRecord], thresholds: &[Threshold]) -> Result<String> {
    let mut html = String::from("<h2>Metrics against their thresholds</h2><div class=\"grid\">");
    for t in thresholds {
        let values: Vec<f64> = sessions
            .iter()
            .filter_map(|s| {
                let columns = s.quality.columns();
                columns.into_iter().find(|c| c.0 == t.column).map(|c| c.3)
            })
            .filter(|v| v.is_finite())
            .collect();
        if values.is_empty() && !sessions.is_empty() {
            continue;
        }
        let unit = if t.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", t.unit)
        };
        let title = format!(
            "{} ({} {}{unit})",
            t.column,
            if t.upper { "max" } else { "min" },
            t.limit
        );
        html.push_str(&histogram_svg(&title, &values, Some(t))?);
    }
    html.push_str("</div>");
    Ok(html)
}

/// Per session: the base path, the chest-relative hand over time and in x–z, the gripper.
fn session_plots(
    catalog: &Catalog,
    sessions: &[SessionRecord],
    frames: &DataFrame,
) -> Result<String> {
    let pe = |source| Error::Polars {
        source,
        path: catalog.root().to_path_buf(),
    };
    let mut html = String::from("<h2>Sessions, one by one</h2>");
    for s in sessions {
        let f = if frames.height() > 0 {
            frames
                .clone()
                .lazy()
                .filter(col("session_id").eq(lit(s.session_id.clone())))
                .collect()
                .map_err(pe)?
        } else {
            frames.clone()
        };
        let (class, word) = verdict(s.accepted);
        let _ = write!(
            html,
            "<h3>{} <small>{} · <span class=\"{class}\">{word}</span></small></h3><div class=\"grid\">",
            esc(&s.source),
            esc(&s.task),
        );
        if f.height() == 0 {
            html.push_str("<p>no frames</p></div>");
            continue;
        }
        html.push_str(&frame_plots(&f)?);
        html.push_str("</div>");
    }
    Ok(html)
}

/// The four plots of one session's frames.
fn frame_plots(f: &DataFrame) -> Result<String> {
    let xy = |a: &str, b: &str| -> Vec<(f64, f64)> {
        f64s(f, a)
            .into_iter()
            .zip(f64s(f, b))
            .filter_map(|(x, y)| Some((x?, y?)))
            .collect()
    };
    let t0 = f64s(f, "t_ns").first().copied().flatten().unwrap_or(0.0);
    let time_of = |name: &str| -> Vec<(f64, f64)> {
        f64s(f, "t_ns")
            .into_iter()
            .zip(f64s(f, name))
            .filter_map(|(t, v)| Some(((t? - t0) * 1e-9, v?)))
            .collect()
    };
    let mut html = lines_svg(
        "base path, top view (m)",
        &[("base", xy("base_x", "base_y"), BLUE)],
        true,
    )?;
    html.push_str(&lines_svg(
        "hand relative to chest (m)",
        &[
            ("x right", time_of("rel_x"), RED),
            ("y down", time_of("rel_y"), GREEN),
            ("z forward", time_of("rel_z"), BLUE),
        ],
        false,
    )?);
    html.push_str(&lines_svg(
        "hand path in chest, x–z (m)",
        &[("x, z", xy("rel_x", "rel_z"), MAGENTA)],
        true,
    )?);
    html.push_str(&lines_svg(
        "gripper aperture over time (s)",
        &[("gripper", time_of("gripper"), BLACK)],
        false,
    )?);
    Ok(html)
}
