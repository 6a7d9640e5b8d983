//! The quality report explains the verdicts of a catalog ingested with a non-default rig
//! (issue 13): the limits drawn are the ones the catalog stored with each verdict, not the
//! built-in defaults, and a rejected session's section says why and where.

mod common;

use common::ok;

#[test]
fn the_report_shows_the_limits_the_sessions_were_judged_against() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (short, long) = (d.join("short"), d.join("long"));
    let c = d.join("c").display().to_string();
    for (out, seconds, seed) in [(&short, "4", "3"), (&long, "8", "4")] {
        ok(&[
            "simulate",
            "--out",
            &out.display().to_string(),
            "--sessions",
            "1",
            "--seed",
            seed,
            "--seconds",
            seconds,
        ]);
    }
    // Stricter than the defaults (2 s, 25 ms): the 4 s session is too short, and every
    // session's image-to-grid offset (7 ms at most in the simulator) exceeds 5 ms somewhere.
    let rig = d.join("strict.toml");
    std::fs::write(&rig, "[quality]\nduration_min_s = 6.0\nsync_max_ms = 5.0\n").unwrap();
    let rig = rig.display().to_string();
    for s in [&short, &long] {
        ok(&[
            "ingest",
            "--catalog",
            &c,
            "--rig",
            &rig,
            &s.display().to_string(),
        ]);
    }
    let listed: serde_json::Value =
        serde_json::from_str(&ok(&["catalog", "--catalog", &c, "ls", "--json"])).unwrap();
    let rows = listed.as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let reasons = |r: &serde_json::Value| r["reject_reasons"].to_string();
    let short_row = rows
        .iter()
        .find(|r| reasons(r).contains("duration_s="))
        .expect("the 4 s session fails the 6 s minimum");
    let short_id = short_row["session_id"].as_str().unwrap();

    // No --rig: the report reads the limits from the catalog.
    let out = d.join("report.html");
    ok(&[
        "catalog",
        "--catalog",
        &c,
        "report",
        "--out",
        &out.display().to_string(),
    ]);
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("duration_s (min 6 s)"), "histogram title");
    assert!(!html.contains("duration_s (min 2 s)"), "not the default");
    assert!(html.contains("sync_max_ms (max 5 ms)"));
    assert!(html.contains("<td>below 6 s</td><td class=\"fail\">1 of 2</td>"));
    assert!(html.contains("2 of 2 sessions, 1 distinct limit set"));
    // Every rejected session's section is open, headed by its id, with its reasons and,
    // for the offset, the times it is exceeded.
    let section = html
        .split(&format!("<details id=\"s-{short_id}\" open>"))
        .nth(1)
        .expect("the short session's section, open")
        .split("</details>")
        .next()
        .unwrap();
    assert!(section.contains(&format!("<code>{short_id}</code>")));
    assert!(section.contains("duration_s="), "{section}");
    assert!(
        section.contains("<code>sync_max_ms</code> above 5 ms at "),
        "{section}"
    );
    assert_eq!(section.matches("data:image/jpeg;base64,").count(), 2);
    // Linked from the metrics table, which marks the failing cell.
    assert!(html.contains(&format!("<a href=\"#s-{short_id}\">")));
    assert!(html.contains("class=\"n fail\""));
    assert!(html.contains(&format!("by mumi {}", env!("CARGO_PKG_VERSION"))));
}
