//! `study.md` and `study.html`: the table in the paper's layout (ours with its 95 %
//! interval, the paper's beside it), the rows' definitions, failure modes, the networks and
//! where it all came from; the HTML page adds a bar chart.

use std::fmt::Write as _;

use mumi_deploy::HandAnchor;
use mumi_sim::Task;
use mumi_training::Consensus;
use plotters::prelude::*;

use crate::config::TaskRecipe;
use crate::error::{Error, Result};
use crate::table::{StudyReport, task_title};

/// How long the invocation that wrote the report took, and its trainings (not in
/// `study.json`, which holds no wall-clock time).
#[derive(Debug, Clone, Default)]
pub struct Timing {
    /// This invocation, s.
    pub wall_s: f64,
    /// Training time per network (`task/network`), s, from its run's epochs.
    pub training_s: Vec<(String, f64)>,
}

fn cell_text(r: &StudyReport, task: Task, row: crate::Row) -> String {
    match r.cell(task, row) {
        Some(c) if c.trials > 0 => format!(
            "{:.0} [{:.0}–{:.0}] ({:.0})",
            c.success_pct, c.ci95_pct[0], c.ci95_pct[1], c.paper_pct
        ),
        _ => "—".into(),
    }
}

fn time_text(t: Option<f64>) -> String {
    t.map_or("N/A".into(), |s| format!("{s:.1}"))
}

/// The table's header and rows as cells of text.
fn table_cells(r: &StudyReport) -> (Vec<String>, Vec<Vec<String>>) {
    let mut head = vec!["Method".to_string()];
    head.extend(Task::ALL.iter().map(|&t| task_title(t).to_string()));
    head.push("Avg. (%)".into());
    head.push("Avg. Time (s)".into());
    let rows = r
        .table
        .iter()
        .map(|t| {
            let mut cells = vec![t.row.title().to_string()];
            cells.extend(Task::ALL.iter().map(|&task| cell_text(r, task, t.row)));
            cells.push(match t.tasks_measured {
                0 => format!("— ({:.1})", t.paper_average_pct),
                _ => format!(
                    "{:.1} [{:.0}–{:.0}] ({:.1})",
                    t.average_pct,
                    t.average_ci95_pct[0],
                    t.average_ci95_pct[1],
                    t.paper_average_pct
                ),
            });
            let paper_time = time_text(t.row.paper().average_time_s);
            cells.push(format!("{} ({paper_time})", time_text(t.average_time_s)));
            cells
        })
        .collect();
    (head, rows)
}

/// What is still to run, in words, while the study is under way: the tasks without trials
/// in some row, over which the averages are not taken. `None` once every cell has trials.
fn under_way(r: &StudyReport) -> Option<String> {
    let pending: Vec<&str> = r
        .settings
        .tasks
        .iter()
        .filter(|&&task| {
            r.settings
                .rows
                .iter()
                .any(|&row| r.cell(task, row).is_none_or(|c| c.trials == 0))
        })
        .map(|&task| task_title(task))
        .collect();
    (!pending.is_empty()).then(|| {
        format!(
            "Under way: {} still to run. Each row's average is over the tasks it has trials \
             on, the paper's beside it over the same tasks.",
            pending.join(", ")
        )
    })
}

fn provenance(r: &StudyReport) -> String {
    let s = &r.settings;
    let latency = s
        .latency_ms
        .map_or("measured".into(), |ms| format!("{ms:.0} ms fixed"));
    let recipes: Vec<String> = r
        .recipes
        .iter()
        .map(|t| format!("{}: {}", task_title(t.task), recipe_text(&t.recipe)))
        .collect();
    format!(
        "Catalog `{}`, snapshot `{}`; {} trials per cell from seed {} (the same seeds in every \
         row); recipe `{}`, per task: {}; Δ = {latency}; episodes of at most {:.0} s from \
         randomised starts (10 cm, ±15°) with object jitter (±2 cm, ±5°). Code {}.",
        r.catalog.display(),
        r.snapshot,
        s.trials,
        s.seed,
        s.recipe.name(),
        recipes.join("; "),
        s.max_s,
        r.code_version
    )
}

/// One task's settings in words: its training, `T_a`, draws and hand anchor.
fn recipe_text(t: &TaskRecipe) -> String {
    let steps = t
        .steps
        .map_or("the preset's epochs".into(), |n| format!("{n} steps"));
    let dropout = match t.delta_state_dropout {
        d if d > 0.0 => format!(", Δs_(t-1) dropped from {:.0} % of samples", 100.0 * d),
        _ => String::new(),
    };
    let draws = match (t.draws, t.consensus) {
        (1, _) => "one chunk drawn per observation".to_string(),
        (n, Consensus::Medoid) => format!("the medoid of {n} draws"),
        (n, Consensus::Mean) => format!("the mean of {n} draws"),
        (n, Consensus::Coherent) => format!("the {n} draws held to the plan (coherent)"),
    };
    let anchor = match t.hand_anchor {
        HandAnchor::Measured => "the measured hand",
        HandAnchor::Commanded => "chunks rolled from the commanded hand",
        HandAnchor::Target => "the hand target as state",
    };
    format!(
        "{steps}{dropout}, T_a = {}, {draws} (diffusion rows), {anchor}",
        t.executed
    )
}

/// `study.md`.
pub fn markdown(r: &StudyReport, timing: &Timing) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Study: Table I in simulation\n");
    let _ = writeln!(
        md,
        "Success %, with its 95 % Wilson interval in brackets and the paper's figure in \
         parentheses.\n"
    );
    let (head, rows) = table_cells(r);
    let _ = writeln!(md, "| {} |", head.join(" | "));
    let _ = writeln!(md, "|{}", "---|".repeat(head.len()));
    for row in rows {
        let _ = writeln!(md, "| {} |", row.join(" | "));
    }
    if let Some(note) = under_way(r) {
        let _ = writeln!(md, "\n{note}");
    }
    let _ = writeln!(md, "\n{}\n", provenance(r));
    let _ = writeln!(md, "## Rows\n");
    for d in &r.rows {
        let _ = writeln!(
            md,
            "- **{}** (`{}`: network `{}`, matching `{}`): {}.",
            d.title,
            d.row,
            d.network,
            d.matching.name(),
            d.definition
        );
    }
    let _ = writeln!(md, "\n## Failure modes (first sub-goal missed)\n");
    for c in r.cells.iter().filter(|c| !c.failure_modes.is_empty()) {
        let modes: Vec<String> = c
            .failure_modes
            .iter()
            .map(|(m, n)| format!("{m} {n}"))
            .collect();
        let _ = writeln!(md, "- {} / {}: {}", c.task, c.row, modes.join(", "));
    }
    let _ = writeln!(md, "\n## Networks\n");
    let _ = writeln!(
        md,
        "| task | network | label set | snapshot | run | parameters | steps | offline hand (mm) | training (s) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for n in &r.networks {
        let key = format!("{}/{}", n.task, n.network);
        let secs = timing
            .training_s
            .iter()
            .find(|(k, _)| *k == key)
            .map_or("—".into(), |(_, s)| format!("{s:.0}"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {secs} |",
            n.task,
            n.network,
            n.labels.label_set,
            n.labels.snapshot,
            n.run.display(),
            n.parameters,
            n.steps,
            n.offline_hand_mm.map_or("—".into(), |m| format!("{m:.1}"))
        );
    }
    let _ = writeln!(md, "\nThis invocation took {:.0} s.", timing.wall_s);
    md
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// `study.html`: the table and a bar chart, self-contained.
pub fn html(r: &StudyReport, timing: &Timing) -> Result<String> {
    let mut h = String::new();
    h.push_str(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>mumi study</title><style>\
         body{font-family:sans-serif;margin:2em;max-width:1200px}\
         table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}\
         td:first-child,th:first-child{text-align:left}</style></head><body>",
    );
    h.push_str("<h1>Study: Table I in simulation</h1>");
    h.push_str(
        "<p>Success %, with its 95 % Wilson interval in brackets and the paper's figure in \
         parentheses.</p><table><tr>",
    );
    let (head, rows) = table_cells(r);
    for c in &head {
        let _ = write!(h, "<th>{}</th>", esc(c));
    }
    h.push_str("</tr>");
    for row in rows {
        h.push_str("<tr>");
        for c in row {
            let _ = write!(h, "<td>{}</td>", esc(&c));
        }
        h.push_str("</tr>");
    }
    h.push_str("</table>");
    if let Some(note) = under_way(r) {
        let _ = write!(h, "<p><b>{}</b></p>", esc(&note));
    }
    let _ = write!(h, "<p>{}</p>", esc(&provenance(r)));
    h.push_str(&chart_svg(r)?);
    h.push_str("<h2>Rows</h2><ul>");
    for d in &r.rows {
        let _ = write!(
            h,
            "<li><b>{}</b> (network {}, matching {}): {}.</li>",
            esc(d.title),
            d.network,
            d.matching.name(),
            esc(d.definition)
        );
    }
    let _ = write!(
        h,
        "</ul><p>This invocation took {:.0} s.</p></body></html>",
        timing.wall_s
    );
    Ok(h)
}

/// Success per row, one bar per task (ours, with its interval), the paper's figure as a
/// black tick on each bar.
pub fn chart_svg(r: &StudyReport) -> Result<String> {
    let chart_err = |e: &dyn std::fmt::Display| Error::Chart {
        reason: e.to_string(),
    };
    let tasks = &r.settings.tasks;
    let rows = &r.settings.rows;
    let slots = tasks.len() + 1;
    let width = (rows.len() * slots) as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1100, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| chart_err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Success per row and task (bars: ours, 95 % CI; ticks: the paper)",
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(70)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..width, 0.0..100.0)
            .map_err(|e| chart_err(&e))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("success %")
            .draw()
            .map_err(|e| chart_err(&e))?;
        let mut labels = Vec::with_capacity(rows.len());
        for (i, &row) in rows.iter().enumerate() {
            let x0 = (i * slots) as f64;
            labels.push((row.name(), chart.backend_coord(&(x0 + 0.1, 0.0))));
            for (j, &task) in tasks.iter().enumerate() {
                let Some(c) = r.cell(task, row) else { continue };
                let colour =
                    Palette99::pick(Task::ALL.iter().position(|&t| t == task).unwrap_or(j));
                let (a, b) = (x0 + j as f64 + 0.1, x0 + j as f64 + 0.9);
                let mid = (a + b) / 2.0;
                // A cell still to run has no bar and no interval, only the paper's tick.
                if c.trials > 0 {
                    chart
                        .draw_series([Rectangle::new(
                            [(a, 0.0), (b, c.success_pct)],
                            colour.filled(),
                        )])
                        .map_err(|e| chart_err(&e))?;
                    chart
                        .draw_series([PathElement::new(
                            vec![(mid, c.ci95_pct[0]), (mid, c.ci95_pct[1])],
                            BLACK,
                        )])
                        .map_err(|e| chart_err(&e))?;
                }
                chart
                    .draw_series([PathElement::new(
                        vec![(a, c.paper_pct), (b, c.paper_pct)],
                        BLACK.stroke_width(3),
                    )])
                    .map_err(|e| chart_err(&e))?;
            }
        }
        for (j, &task) in tasks.iter().enumerate() {
            let colour = Palette99::pick(Task::ALL.iter().position(|&t| t == task).unwrap_or(j));
            chart
                .draw_series([Rectangle::new([(0.0, 0.0), (0.0, 0.0)], colour.filled())])
                .map_err(|e| chart_err(&e))?
                .label(task_title(task))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| chart_err(&e))?;
        for (name, (x, y)) in labels {
            root.draw(&Text::new(name, (x, y + 8), ("sans-serif", 12).into_font()))
                .map_err(|e| chart_err(&e))?;
        }
        root.present().map_err(|e| chart_err(&e))?;
    }
    Ok(svg)
}
