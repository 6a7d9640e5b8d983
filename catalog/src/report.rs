//! The data-quality report: one self-contained HTML page (no network, plots as inline SVG
//! drawn with plotters) with the sessions table, each metric's histogram against its
//! threshold, the share of recorded time that passed, and per-session plots of the base path,
//! the chest-relative hand path and the gripper.

use std::fmt::Write as _;

use plotters::prelude::*;
use polars::prelude::*;

use crate::catalog::{At, Catalog};
use crate::{Error, Result};

/// A quality threshold to draw on its metric's histogram.
#[derive(Debug, Clone, PartialEq)]
pub struct Threshold {
    /// The `sessions` column, e.g. `anchor_rms_mm_hand`.
    pub column: String,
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

/// Builds the report of the catalog as of `at`.
pub fn report(catalog: &Catalog, at: &At, thresholds: &[Threshold]) -> Result<String> {
    let sessions = catalog.sessions(at)?;
    let frames = catalog.frames(at, None, false)?;
    let pe = |source| Error::Polars {
        source,
        path: catalog.root().to_path_buf(),
    };
    let sessions = if sessions.height() > 0 {
        sessions
            .sort(["task", "source"], Default::default())
            .map_err(pe)?
    } else {
        sessions
    };
    let n = sessions.height();
    let ids = strs(&sessions, "session_id");
    let accepted: Vec<bool> = sessions
        .column("accepted")
        .ok()
        .and_then(|c| {
            c.bool()
                .ok()
                .map(|b| b.iter().map(|x| x.unwrap_or(false)).collect())
        })
        .unwrap_or_default();
    let durations: Vec<f64> = f64s(&sessions, "duration_s")
        .into_iter()
        .map(|d| d.unwrap_or(0.0))
        .collect();
    let total: f64 = durations.iter().sum();
    let passed: f64 = durations
        .iter()
        .zip(&accepted)
        .filter(|(_, a)| **a)
        .map(|(d, _)| d)
        .sum();

    let mut html = String::new();
    let _ = write!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>Mobile UMI data quality</title><style>\
         body{{font-family:sans-serif;margin:24px;color:#222}} table{{border-collapse:collapse;font-size:13px}} \
         td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left}} .ok{{color:#080;font-weight:bold}} .bad{{color:#b00;font-weight:bold}} \
         .grid{{display:flex;flex-wrap:wrap;gap:8px}} h3{{margin-bottom:4px}}</style></head><body>\
         <h1>Mobile UMI — data quality</h1><p>Catalog <code>{}</code>, {}.</p>\
         <p><b>{n}</b> sessions, <b>{}</b> accepted, <b>{}</b> rejected; <b>{:.1} %</b> of {:.1} s of recorded time passed.</p>",
        esc(&catalog.root().display().to_string()),
        match at {
            At::Latest => "newest versions".to_string(),
            At::Snapshot(s) => format!("snapshot <code>{}</code>", esc(s)),
        },
        accepted.iter().filter(|a| **a).count(),
        accepted.iter().filter(|a| !**a).count(),
        if total > 0.0 {
            100.0 * passed / total
        } else {
            0.0
        },
        total
    );

    // Sessions table.
    html.push_str("<h2>Sessions</h2><table><tr><th>session</th><th>task</th><th>verdict</th><th>s</th><th>frames</th><th>reasons</th><th>source</th></tr>");
    let reasons: Vec<String> = sessions
        .column("reject_reasons")
        .ok()
        .and_then(|c| {
            c.list().ok().map(|l| {
                (0..l.len())
                    .map(|i| {
                        l.get_as_series(i)
                            .and_then(|s| {
                                s.str()
                                    .ok()
                                    .map(|ca| ca.iter().flatten().collect::<Vec<_>>().join(", "))
                            })
                            .unwrap_or_default()
                    })
                    .collect()
            })
        })
        .unwrap_or_default();
    let (mut tasks, mut sources) = (strs(&sessions, "task"), strs(&sessions, "source"));
    // A column missing from an older catalog reads as empty: pad every column to n rows.
    let mut ids = ids;
    let mut accepted = accepted;
    let mut durations = durations;
    ids.resize(n, String::new());
    tasks.resize(n, String::new());
    sources.resize(n, String::new());
    accepted.resize(n, false);
    durations.resize(n, 0.0);
    let n_frames = f64s(&sessions, "n_frames");
    for i in 0..n {
        let _ = write!(
            html,
            "<tr><td><code>{}</code></td><td>{}</td><td class=\"{}\">{}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&ids[i]),
            esc(&tasks[i]),
            if accepted[i] { "ok" } else { "bad" },
            if accepted[i] { "pass" } else { "fail" },
            durations[i],
            n_frames.get(i).copied().flatten().unwrap_or(0.0),
            esc(reasons.get(i).map(String::as_str).unwrap_or("")),
            esc(&sources[i])
        );
    }
    html.push_str("</table>");

    // Metric histograms.
    html.push_str("<h2>Metrics against their thresholds</h2><div class=\"grid\">");
    for t in thresholds {
        let values: Vec<f64> = f64s(&sessions, &t.column).into_iter().flatten().collect();
        if values.is_empty() && n > 0 {
            continue;
        }
        let title = format!(
            "{} ({} {})",
            t.column,
            if t.upper { "max" } else { "min" },
            t.limit
        );
        html.push_str(&histogram_svg(&title, &values, Some(t))?);
    }
    html.push_str("</div>");

    // Per-session plots.
    html.push_str("<h2>Sessions, one by one</h2>");
    for i in 0..n {
        let id = &ids[i];
        let f = if frames.height() > 0 {
            frames
                .clone()
                .lazy()
                .filter(col("session_id").eq(lit(id.clone())))
                .collect()
                .map_err(pe)?
        } else {
            frames.clone()
        };
        let _ = write!(
            html,
            "<h3>{} <small>{} · <span class=\"{}\">{}</span></small></h3><div class=\"grid\">",
            esc(&sources[i]),
            esc(&tasks[i]),
            if accepted[i] { "ok" } else { "bad" },
            if accepted[i] { "pass" } else { "fail" }
        );
        if f.height() == 0 {
            html.push_str("<p>no frames</p></div>");
            continue;
        }
        let xy = |a: &str, b: &str| -> Vec<(f64, f64)> {
            f64s(&f, a)
                .into_iter()
                .zip(f64s(&f, b))
                .filter_map(|(x, y)| Some((x?, y?)))
                .collect()
        };
        let t0 = f64s(&f, "t_ns").first().copied().flatten().unwrap_or(0.0);
        let time_of = |name: &str| -> Vec<(f64, f64)> {
            f64s(&f, "t_ns")
                .into_iter()
                .zip(f64s(&f, name))
                .filter_map(|(t, v)| Some(((t? - t0) * 1e-9, v?)))
                .collect()
        };
        html.push_str(&lines_svg(
            "base path, top view (m)",
            &[("base", xy("base_x", "base_y"), BLUE)],
            true,
        )?);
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
        html.push_str("</div>");
    }
    html.push_str("</body></html>\n");
    Ok(html)
}
