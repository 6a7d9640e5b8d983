//! Corrupted variants of a fixture — truncated at many offsets, single bytes flipped — never
//! panic, and every variant damaged inside its data section is rejected with a named reason.

use std::path::{Path, PathBuf};

use mumi_ingest::{IngestConfig, ingest_one};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/session-a.mcap")
}

/// Where the data section ends: the offset of the DataEnd record (opcode 0x0F).
fn data_end(bytes: &[u8]) -> usize {
    let footer = mcap::read::footer(bytes).unwrap();
    // The summary starts right after the data end record (13 bytes: op + len + crc).
    footer.summary_start as usize - 13
}

#[test]
fn truncations_are_rejected_with_a_reason() {
    let bytes = std::fs::read(fixture()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = IngestConfig::default();
    let end = data_end(&bytes);
    let n = 24;
    for k in 0..n {
        let cut = 1 + k * (end - 1) / n;
        let path = dir.path().join(format!("cut-{cut}.mcap"));
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let p = ingest_one(&path, &cfg);
        assert!(!p.accepted(), "cut at {cut} accepted");
        let named = p
            .reject_reasons
            .iter()
            .any(|r| r == "truncated" || r == "not_mcap");
        assert!(named, "cut at {cut}: {:?}", p.reject_reasons);
    }
}

#[test]
fn flipped_bytes_never_panic_and_damage_is_named() {
    let bytes = std::fs::read(fixture()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cfg = IngestConfig::default();
    let end = data_end(&bytes);
    let mut rejected = 0;
    let n = 24;
    for k in 0..n {
        // Spread over the whole file, the summary included.
        let at = 9 + k * (bytes.len() - 10) / n;
        let mut bad = bytes.clone();
        bad[at] ^= 0x5a;
        let path = dir.path().join(format!("flip-{at}.mcap"));
        std::fs::write(&path, &bad).unwrap();
        let p = ingest_one(&path, &cfg);
        if at < end {
            assert!(!p.accepted(), "flip at {at} (data section) accepted");
            assert!(!p.reject_reasons.is_empty());
            rejected += 1;
        }
        // A flip after the data section leaves the data whole: it may be accepted.
    }
    assert!(rejected > n / 2);
}

#[test]
fn not_mcap_and_empty_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = IngestConfig::default();
    for (name, content) in [
        ("empty.mcap", &b""[..]),
        ("text.mcap", &b"this is not an mcap file at all"[..]),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, content).unwrap();
        let p = ingest_one(&path, &cfg);
        assert_eq!(p.reject_reasons, vec!["not_mcap".to_string()], "{name}");
        assert!(p.frames.is_empty());
    }
}
