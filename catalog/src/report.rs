//! The data-quality report: one self-contained HTML page (no network, plots as inline SVG
//! drawn with plotters, thumbnails as inline JPEG) that explains every verdict.
//!
//! What it holds, top to bottom: what was read (catalog, snapshot, table versions, mumi
//! version, when the page was made); the quality gate as the sessions were judged — each
//! checked metric with the limit(s) the catalog stored with the verdicts (a rig's `[quality]`
//! at ingest), and how many sessions fail it; the label sets; a metrics table with one row per
//! session, failing cells marked, linking to the session's section; each checked metric's
//! histogram, bars split into the sessions that pass and fail it, its limit(s) drawn; and per
//! session a collapsible section headed by its id: source, ingest, reasons with the time span
//! that fails where the frames show it, a chest and a hand thumbnail, the base path, the
//! chest-relative hand path and the gripper.
//!
//! Limits come from the catalog: each `sessions` row stores the limits it was judged
//! against ([`SessionRecord::quality_limits`]); the thresholds a caller passes are used only
//! for rows written before limits were stored.

use std::collections::HashMap;
use std::fmt::Write as _;

use base64::Engine as _;
use plotters::prelude::*;
use polars::prelude::*;

use crate::catalog::{At, Catalog, TableVersions, now_ms};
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

impl Threshold {
    /// The limit `session` was judged against: the one stored with its verdict, else this
    /// threshold's (a row written before limits were stored).
    fn limit_for(&self, session: &SessionRecord) -> f64 {
        session
            .quality_limits
            .as_ref()
            .and_then(|l| l.get(&self.column))
            .copied()
            .unwrap_or(self.limit)
    }

    /// Whether `value` fails against `limit`, as the gate decides (a value that could not
    /// be computed fails nothing).
    fn fails(&self, value: f64, limit: f64) -> bool {
        crate::quality::fails(self.upper, value, limit)
    }

    fn unit_suffix(&self) -> String {
        if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        }
    }
}

/// One checked metric over the sessions: each session's value and the limit it was judged
/// against, in the sessions' order.
struct Gate<'a> {
    threshold: &'a Threshold,
    values: Vec<f64>,
    limits: Vec<f64>,
}

impl Gate<'_> {
    fn failing(&self, i: usize) -> bool {
        self.threshold.fails(self.values[i], self.limits[i])
    }

    /// The distinct limits, ascending.
    fn distinct_limits(&self) -> Vec<f64> {
        let mut l: Vec<f64> = self
            .limits
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        l.sort_by(f64::total_cmp);
        l.dedup();
        l
    }

    /// `max 30 mm`, or `max 20–30 mm` when sessions were judged against different limits.
    fn rule(&self) -> String {
        let side = if self.threshold.upper { "max" } else { "min" };
        let unit = self.threshold.unit_suffix();
        match self.distinct_limits().as_slice() {
            [] => format!("{side} —"),
            [one] => format!("{side} {one}{unit}"),
            [lo, .., hi] => format!("{side} {lo}–{hi}{unit}"),
        }
    }
}

fn gates<'a>(sessions: &[SessionRecord], thresholds: &'a [Threshold]) -> Vec<Gate<'a>> {
    thresholds
        .iter()
        .map(|t| Gate {
            threshold: t,
            values: sessions
                .iter()
                .map(|s| {
                    s.quality
                        .columns()
                        .into_iter()
                        .find(|c| c.0 == t.column)
                        .map_or(f64::NAN, |c| c.3)
                })
                .collect(),
            limits: sessions.iter().map(|s| t.limit_for(s)).collect(),
        })
        // A metric no session has (e.g. a node the rig does not record) is left out.
        .filter(|g| sessions.is_empty() || g.values.iter().any(|v| v.is_finite()))
        .collect()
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

/// A time in ms since the epoch as `2026-12-17 01:37:14 UTC`.
fn utc(ms: i64) -> String {
    chrono::DateTime::from_timestamp_millis(ms).map_or_else(
        || format!("{ms} ms"),
        |t| t.format("%Y-%m-%d %H:%M:%S UTC").to_string(),
    )
}

/// Tick labels readable at the page's size.
const TICK_FONT: (&str, u32) = ("sans-serif", 13);
const PASS: RGBColor = RGBColor(46, 139, 87);
const FAIL: RGBColor = RGBColor(200, 40, 40);

/// A metric's histogram over the sessions, each bar split into the sessions that pass it
/// (green, below) and fail it (red, above), its limits as dashed red lines.
fn histogram_svg(gate: &Gate) -> Result<String> {
    let t = gate.threshold;
    let limits = gate.distinct_limits();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (400, 260)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let finite = gate.values.iter().copied().filter(|v| v.is_finite());
        let (mut lo, mut hi) = range(finite.chain(limits.iter().copied()));
        let pad = (hi - lo) * 0.05;
        lo -= pad;
        hi += pad;
        let bins = 20usize;
        let width = (hi - lo) / bins as f64;
        let mut counts = vec![[0u32; 2]; bins];
        for (i, v) in gate.values.iter().enumerate() {
            if v.is_finite() {
                let bin = (((v - lo) / width) as usize).min(bins - 1);
                counts[bin][usize::from(gate.failing(i))] += 1;
            }
        }
        let top = counts.iter().map(|c| c[0] + c[1]).max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{} ({})", t.column, gate.rule()),
                ("sans-serif", 15),
            )
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(44)
            .build_cartesian_2d(lo..hi, 0u32..top + 1)
            .map_err(plot_err)?;
        let x_desc = if t.unit.is_empty() {
            "count".to_owned()
        } else {
            t.unit.to_owned()
        };
        chart
            .configure_mesh()
            .x_labels(5)
            .y_labels(4)
            .x_desc(x_desc)
            .y_desc("sessions")
            .label_style(TICK_FONT)
            .axis_desc_style(TICK_FONT)
            .draw()
            .map_err(plot_err)?;
        let bar = |i: usize, from: u32, to: u32, color: RGBColor| {
            let x0 = lo + i as f64 * width;
            Rectangle::new([(x0, from), (x0 + width * 0.92, to)], color.filled())
        };
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c[0] > 0)
                    .map(|(i, c)| bar(i, 0, c[0], PASS)),
            )
            .map_err(plot_err)?
            .label("pass")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], PASS.filled()));
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c[1] > 0)
                    .map(|(i, c)| bar(i, c[0], c[0] + c[1], FAIL)),
            )
            .map_err(plot_err)?
            .label("fail")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], FAIL.filled()));
        for &limit in &limits {
            chart
                .draw_series(DashedLineSeries::new(
                    [(limit, 0), (limit, top + 1)],
                    6,
                    4,
                    FAIL.stroke_width(2),
                ))
                .map_err(plot_err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(TICK_FONT)
            .border_style(BLACK.mix(0.3))
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// A named polyline and its colour.
type Series<'a> = (&'a str, Vec<(f64, f64)>, RGBColor);

/// A line plot of one or more series over a shared x, with axis titles.
fn lines_svg(
    title: &str,
    (x_desc, y_desc): (&str, &str),
    series: &[Series],
    equal_aspect: bool,
) -> Result<String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (320, 250)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (mut x0, mut x1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
        let (mut y0, mut y1) = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
        if equal_aspect {
            let span = (x1 - x0).max(y1 - y0) * 0.55;
            let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
            (x0, x1, y0, y1) = (cx - span, cx + span, cy - span, cy + span);
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(38)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(plot_err)?;
        chart
            .configure_mesh()
            .x_labels(4)
            .y_labels(4)
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style(TICK_FONT)
            .axis_desc_style(TICK_FONT)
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
                .label_font(TICK_FONT)
                .border_style(BLACK.mix(0.3))
                .background_style(WHITE.mix(0.8))
                .draw()
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Builds the report of the catalog as of `at`. `thresholds` name the checked metrics (their
/// units and sides) and give the limits of rows written before the catalog stored them.
pub fn report(catalog: &Catalog, at: &At, thresholds: &[Threshold]) -> Result<String> {
    let mut sessions = catalog.session_records(at)?;
    sessions.sort_by(|a, b| (&a.task, &a.session_id).cmp(&(&b.task, &b.session_id)));
    let frames = catalog.frames(at, None, false)?;
    let gates = gates(&sessions, thresholds);
    let mut html = head(catalog, at, &sessions)?;
    html.push_str(&gate_table(&sessions, &gates));
    html.push_str(&label_sets(catalog, at)?);
    html.push_str(&sessions_table(&sessions, &frames, &gates));
    html.push_str("<h2>Metrics against their limits</h2><div class=\"grid\">");
    for g in &gates {
        html.push_str(&histogram_svg(g)?);
    }
    html.push_str("</div>");
    html.push_str(&session_sections(catalog, at, &sessions, &frames, &gates)?);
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

/// The page head: what was read, when, by which version; the verdicts and the share of
/// recorded time that passed.
fn head(catalog: &Catalog, at: &At, sessions: &[SessionRecord]) -> Result<String> {
    let total: f64 = sessions.iter().map(|s| s.duration_s()).sum();
    let passed: f64 = sessions
        .iter()
        .filter(|s| s.accepted)
        .map(|s| s.duration_s())
        .sum();
    let accepted = sessions.iter().filter(|s| s.accepted).count();
    let (what, versions) = match at {
        At::Latest => ("newest versions".to_owned(), catalog.versions()?),
        At::Snapshot(name) => {
            let s = catalog.snapshot(name)?;
            (
                format!(
                    "snapshot <code>{}</code> (made {})",
                    esc(name),
                    utc(s.created_at_ms)
                ),
                s.versions,
            )
        }
    };
    let TableVersions {
        sessions: sv,
        frames: fv,
        labels: lv,
        label_sets: lsv,
    } = versions;
    let mut ingest_versions: Vec<&str> =
        sessions.iter().map(|s| s.ingest_version.as_str()).collect();
    ingest_versions.sort_unstable();
    ingest_versions.dedup();
    let mut html = String::new();
    let _ = write!(
        html,
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>Mobile UMI data quality</title><style>\
         body{{font-family:sans-serif;margin:24px;color:#222}} table{{border-collapse:collapse;font-size:13px}} \
         td,th{{border:1px solid #ccc;padding:3px 6px;text-align:left}} td.n{{text-align:right}} \
         .ok{{color:#1b7a3e;font-weight:bold}} .bad{{color:#b00;font-weight:bold}} td.fail{{background:#fbe3e3;color:#900}} \
         .grid{{display:flex;flex-wrap:wrap;gap:8px;align-items:flex-start}} .scroll{{overflow-x:auto}} \
         details{{border-top:1px solid #ddd;padding:6px 0}} summary{{cursor:pointer;font-size:15px}} \
         .thumb img{{height:120px;margin-right:6px;border:1px solid #ccc}} .meta{{color:#555;font-size:13px}}</style></head><body>\
         <h1>Mobile UMI — data quality</h1>\
         <p class=\"meta\">Catalog <code>{}</code>, {what}: tables <code>sessions</code> v{sv}, <code>frames</code> v{fv}, <code>labels</code> {}, <code>label_sets</code> {}. \
         Written {} by mumi {}; sessions ingested by ingest {}.</p>\
         <p><b>{}</b> sessions, <b class=\"ok\">{accepted}</b> accepted, <b class=\"bad\">{}</b> rejected; <b>{:.1} %</b> of {:.1} s of recorded time passed.</p>",
        esc(&catalog.root().display().to_string()),
        lv.map_or("(none)".to_owned(), |v| format!("v{v}")),
        lsv.map_or("(none)".to_owned(), |v| format!("v{v}")),
        utc(now_ms()),
        env!("CARGO_PKG_VERSION"),
        esc(&ingest_versions.join(", ")),
        sessions.len(),
        sessions.len() - accepted,
        if total > 0.0 {
            (100.0 * passed / total).max(0.0)
        } else {
            0.0
        },
        total
    );
    Ok(html)
}

/// The quality gate as the sessions were judged: each checked metric, its limit(s), how many
/// sessions fail it; and whether the limits came from the catalog.
fn gate_table(sessions: &[SessionRecord], gates: &[Gate]) -> String {
    let stored = sessions
        .iter()
        .filter(|s| s.quality_limits.is_some())
        .count();
    let mut sets: Vec<String> = sessions
        .iter()
        .filter_map(|s| s.quality_limits.as_ref())
        .map(|l| format!("{l:?}"))
        .collect();
    sets.sort_unstable();
    sets.dedup();
    let mut html = String::from("<h2>The quality gate</h2><p class=\"meta\">");
    let _ = write!(
        html,
        "Limits as stored with each verdict at ingest (the rig's <code>[quality]</code>): {stored} of {} sessions, {} distinct limit set{}",
        sessions.len(),
        sets.len(),
        if sets.len() == 1 { "" } else { "s" }
    );
    if stored < sessions.len() {
        let _ = write!(
            html,
            "; {} session(s) ingested before limits were stored are shown against the limits given to the report",
            sessions.len() - stored
        );
    }
    html.push_str(
        ".</p><table><tr><th>metric</th><th>fails when</th><th>sessions failing</th></tr>",
    );
    for g in gates {
        let failing = (0..sessions.len()).filter(|&i| g.failing(i)).count();
        let class = if failing > 0 { " class=\"fail\"" } else { "" };
        let side = if g.threshold.upper { "above" } else { "below" };
        let limits: Vec<String> = g.distinct_limits().iter().map(f64::to_string).collect();
        let _ = write!(
            html,
            "<tr><td><code>{}</code></td><td>{side} {}{}</td><td{class}>{failing} of {}</td></tr>",
            esc(&g.threshold.column),
            limits.join(" / "),
            g.threshold.unit_suffix(),
            sessions.len()
        );
    }
    html.push_str("</table>");
    html
}

/// Each label set as of `at`: its frame, snapshot, sessions, frames and valid frames, as
/// `label_sets` lists them.
fn label_sets(catalog: &Catalog, at: &At) -> Result<String> {
    let sets = catalog.label_set_infos(at)?;
    let mut html = String::from("<h2>Label sets</h2>");
    if sets.is_empty() {
        html.push_str("<p class=\"meta\">none</p>");
        return Ok(html);
    }
    html.push_str(
        "<table><tr><th>label set</th><th>variant</th><th>built from</th><th>sessions</th><th>frames</th><th>valid</th><th>labeling</th><th>built</th></tr>",
    );
    for set in sets {
        let h = &set.header;
        let _ = write!(
            html,
            "<tr><td><code>{}</code></td><td>{}</td><td>snapshot <code>{}</code> (sessions v{}, frames v{})</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td><td>{}</td></tr>",
            esc(&h.name),
            esc(&h.variant),
            esc(&h.snapshot),
            h.snapshot_sessions_version,
            h.snapshot_frames_version,
            set.sessions,
            set.frames,
            set.valid_frames,
            esc(&h.labeling_version),
            set.created_at_ms.map_or("—".to_owned(), utc),
        );
    }
    html.push_str("</table>");
    Ok(html)
}

fn anchor(session_id: &str) -> String {
    format!("s-{}", esc(session_id))
}

fn number(v: f64) -> String {
    if !v.is_finite() {
        "—".to_owned()
    } else if v == v.round() && v.abs() < 1e6 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

/// One row per session: its id (a link to its section), task, verdict, length, frames and
/// every checked metric, the failing ones marked.
fn sessions_table(sessions: &[SessionRecord], frames: &DataFrame, gates: &[Gate]) -> String {
    let mut n_frames: HashMap<String, usize> = HashMap::new();
    for id in strs(frames, "session_id") {
        *n_frames.entry(id).or_default() += 1;
    }
    let mut html = String::from(
        "<h2>Sessions</h2><div class=\"scroll\"><table><tr><th>session</th><th>task</th><th>verdict</th><th>s</th><th>frames</th>",
    );
    for g in gates {
        let _ = write!(html, "<th>{}</th>", esc(&g.threshold.column));
    }
    html.push_str("</tr>");
    for (i, s) in sessions.iter().enumerate() {
        let (class, word) = verdict(s.accepted);
        let _ = write!(
            html,
            "<tr><td><a href=\"#{}\"><code>{}</code></a></td><td>{}</td><td class=\"{class}\">{word}</td><td class=\"n\">{:.1}</td><td class=\"n\">{}</td>",
            anchor(&s.session_id),
            esc(&s.session_id),
            esc(&s.task),
            s.duration_s(),
            n_frames.get(&s.session_id).copied().unwrap_or(0),
        );
        for g in gates {
            let class = if g.failing(i) { "n fail" } else { "n" };
            let _ = write!(html, "<td class=\"{class}\">{}</td>", number(g.values[i]));
        }
        html.push_str("</tr>");
    }
    html.push_str("</table></div>");
    html
}

/// The spans of frames (times from the first, s) where `bad` holds, as `1.2–3.4 s`.
fn spans(t_s: &[f64], bad: &[bool]) -> Vec<String> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, &b) in bad.iter().enumerate() {
        match (b, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push((s, i - 1));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        out.push((s, bad.len() - 1));
    }
    out.into_iter()
        .map(|(a, b)| {
            if a == b {
                format!("{:.1} s", t_s[a])
            } else {
                format!("{:.1}–{:.1} s", t_s[a], t_s[b])
            }
        })
        .collect()
}

/// Where in the session a failed check fails, for the checks the stored frames show: the
/// image-to-grid offset and the base's distance from its first pose.
fn failing_spans(f: &DataFrame, gates: &[Gate], i: usize) -> Vec<String> {
    let t: Vec<f64> = f64s(f, "t_ns").into_iter().flatten().collect();
    let Some(&t0) = t.first() else {
        return Vec::new();
    };
    let t_s: Vec<f64> = t.iter().map(|t| (t - t0) * 1e-9).collect();
    let mut out = Vec::new();
    for g in gates.iter().filter(|g| g.failing(i)) {
        let limit = g.limits[i];
        let bad: Vec<bool> = match g.threshold.column.as_str() {
            "sync_max_ms" => f64s(f, "chest_image_dt_ms")
                .into_iter()
                .zip(f64s(f, "hand_image_dt_ms"))
                .map(|(a, b)| a.unwrap_or(0.0).abs().max(b.unwrap_or(0.0).abs()) > limit)
                .collect(),
            "displacement_m" => {
                let (x, y) = (f64s(f, "base_x"), f64s(f, "base_y"));
                let (x0, y0) = (x[0].unwrap_or(0.0), y[0].unwrap_or(0.0));
                x.iter()
                    .zip(&y)
                    .map(|(x, y)| (x.unwrap_or(x0) - x0).hypot(y.unwrap_or(y0) - y0) > limit)
                    .collect()
            }
            _ => continue,
        };
        if bad.len() == t_s.len() && bad.iter().any(|b| *b) {
            out.push(format!(
                "<code>{}</code> {} {}{} at {}",
                g.threshold.column,
                if g.threshold.upper { "above" } else { "below" },
                limit,
                g.threshold.unit_suffix(),
                spans(&t_s, &bad).join(", ")
            ));
        }
    }
    out
}

/// A session's chest and hand images at the middle of its grid, inline.
fn thumbnails(catalog: &Catalog, at: &At, session_id: &str) -> Result<String> {
    let frames = catalog.frame_records(at, session_id, true)?;
    let Some(mid) = frames.get(frames.len() / 2) else {
        return Ok(String::new());
    };
    let b64 = base64::engine::general_purpose::STANDARD;
    let mut html = String::from("<div class=\"thumb\">");
    for (name, jpeg) in [("chest", &mid.chest_jpeg), ("hand", &mid.hand_jpeg)] {
        if !jpeg.is_empty() {
            let _ = write!(
                html,
                "<img alt=\"{name} camera at {:.1} s\" title=\"{name} camera, frame {}\" src=\"data:image/jpeg;base64,{}\">",
                (mid.t_ns - frames[0].t_ns) as f64 * 1e-9,
                mid.frame_index,
                b64.encode(jpeg)
            );
        }
    }
    html.push_str("</div>");
    Ok(html)
}

/// Per session, a collapsible section headed by its id (open for a rejected one): source,
/// ingest, reasons and where they fail, thumbnails, plots.
fn session_sections(
    catalog: &Catalog,
    at: &At,
    sessions: &[SessionRecord],
    frames: &DataFrame,
    gates: &[Gate],
) -> Result<String> {
    let pe = |source| Error::Polars {
        source,
        path: catalog.root().to_path_buf(),
    };
    let mut html = String::from("<h2>Sessions, one by one</h2>");
    for (i, s) in sessions.iter().enumerate() {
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
            "<details id=\"{}\"{}><summary><code>{}</code> · {} · <span class=\"{class}\">{word}</span> · {:.1} s</summary>\
             <p class=\"meta\">Source <code>{}</code>; operator {}; ingested {} by ingest {} (run <code>{}</code>).</p>",
            anchor(&s.session_id),
            if s.accepted { "" } else { " open" },
            esc(&s.session_id),
            esc(&s.task),
            s.duration_s(),
            esc(&s.source),
            esc(&s.operator),
            utc(s.ingested_at_ms),
            esc(&s.ingest_version),
            esc(&s.ingest_id),
        );
        if !s.reject_reasons.is_empty() {
            html.push_str("<p><b>Rejected:</b></p><ul>");
            for r in &s.reject_reasons {
                let _ = write!(html, "<li><code>{}</code></li>", esc(r));
            }
            html.push_str("</ul>");
            let where_ = failing_spans(&f, gates, i);
            if !where_.is_empty() {
                let _ = write!(html, "<p>Where: {}.</p>", where_.join("; "));
            }
        }
        if f.height() == 0 {
            html.push_str("<p>no frames</p></details>");
            continue;
        }
        html.push_str(&thumbnails(catalog, at, &s.session_id)?);
        html.push_str("<div class=\"grid\">");
        html.push_str(&frame_plots(&f)?);
        html.push_str("</div></details>");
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
        "base path, top view",
        ("x (m)", "y (m)"),
        &[("base", xy("base_x", "base_y"), BLUE)],
        true,
    )?;
    html.push_str(&lines_svg(
        "hand relative to chest",
        ("time (s)", "position (m)"),
        &[
            ("x right", time_of("rel_x"), RED),
            ("y down", time_of("rel_y"), GREEN),
            ("z forward", time_of("rel_z"), BLUE),
        ],
        false,
    )?);
    html.push_str(&lines_svg(
        "hand path in chest, x–z",
        ("x right (m)", "z forward (m)"),
        &[("x, z", xy("rel_x", "rel_z"), MAGENTA)],
        true,
    )?);
    html.push_str(&lines_svg(
        "gripper aperture",
        ("time (s)", "aperture (0–1)"),
        &[("gripper", time_of("gripper"), BLACK)],
        false,
    )?);
    Ok(html)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_join_consecutive_frames() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5];
        let bad = [false, true, true, false, false, true];
        assert_eq!(spans(&t, &bad), ["0.1–0.2 s", "0.5 s"]);
        assert!(spans(&t, &[false; 6]).is_empty());
    }

    #[test]
    fn a_gate_judges_each_session_by_its_own_limit() {
        let t = Threshold {
            column: "duration_s".into(),
            unit: "s",
            limit: 2.0,
            upper: false,
        };
        let g = Gate {
            threshold: &t,
            values: vec![3.0, 3.0, f64::NAN],
            limits: vec![2.0, 5.0, 5.0],
        };
        assert!(!g.failing(0));
        assert!(g.failing(1), "3 s is below the stricter 5 s");
        assert!(
            !g.failing(2),
            "a value not computed fails nothing, as at the gate"
        );
        assert_eq!(g.rule(), "min 2–5 s");
    }
}
