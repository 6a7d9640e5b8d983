//! Names confined (issue 14, case 1 and 2): a snapshot or label-set name that is absolute,
//! climbs with `..`, holds a separator, a space or non-ASCII is refused with the rule, and
//! nothing is created outside the catalog; valid names with `+`, `.` and `-` work end to end.

mod common;

use common::{fails, ok};

#[test]
fn names_that_could_escape_the_catalog_are_refused_and_valid_ones_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let p = |n: &str| d.join(n).display().to_string();
    let (s, c) = (p("s"), p("c"));
    ok(&[
        "simulate",
        "--out",
        &s,
        "--sessions",
        "1",
        "--seed",
        "4",
        "--seconds",
        "6",
    ]);
    ok(&["ingest", "--catalog", &c, &s]);
    let outside = d.join("outside");
    let absolute = outside.join("y").display().to_string();
    for bad in [
        absolute.as_str(),
        "../../../z",
        "a/b",
        "with space",
        "naïve",
        "..",
    ] {
        let e = fails(&["catalog", "--catalog", &c, "snapshot", "create", bad]);
        assert!(
            e.contains("snapshot name") && e.contains("A-Z"),
            "{bad}: {e}"
        );
        let e = fails(&["label", "--catalog", &c, "--snapshot", "v1", "--name", bad]);
        assert!(e.contains("name"), "{bad}: {e}");
    }
    assert!(!outside.exists());
    let listed = ok(&["catalog", "--catalog", &c, "snapshot", "ls", "--json"]);
    let listed: serde_json::Value = serde_json::from_str(&listed).unwrap();
    assert_eq!(listed, serde_json::json!([]), "no snapshot was made");

    // Valid names of the rule's other characters go all the way to a pinned label set.
    ok(&["catalog", "--catalog", &c, "snapshot", "create", "v1.0-raw"]);
    ok(&[
        "label",
        "--catalog",
        &c,
        "--snapshot",
        "v1.0-raw",
        "--name",
        "chest_2026.12",
    ]);
    ok(&[
        "catalog",
        "--catalog",
        &c,
        "snapshot",
        "create",
        "v1.0-raw+chest_2026.12",
    ]);
    let labels = ok(&["catalog", "--catalog", &c, "labels"]);
    assert!(labels.contains("chest_2026.12"), "{labels}");
}
