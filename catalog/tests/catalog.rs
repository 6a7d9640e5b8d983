//! The catalog's Delta tables: append, dedupe, read back with Polars, snapshots and time
//! travel, and frames of uncommitted sessions staying invisible.

use mumi_catalog::{
    At, Catalog, Error, FrameRecord, Metric, Quality, SessionBatch, SessionFilter, SessionRecord,
};

/// The metrics of a test session with `frames` frames: one not computed (NaN).
fn quality(frames: usize) -> Quality {
    let mut q = Quality::default();
    q.set(Metric::Duration, frames as f64 / 10.0);
    q.set_node(Metric::BoardDetections, 0, 12.0);
    q.set_node(Metric::BoardDetections, 1, 9.0);
    q.set_node(Metric::AnchorRmsMm, 0, 3.1);
    q.set_node(Metric::AnchorRmsMm, 1, f64::NAN);
    q.set_node(Metric::StampsBackwards, 1, 2.0);
    q.set(Metric::LateralSpeed, 0.01);
    q.set(Metric::SyncMax, 7.0);
    q.set(Metric::GripperDetections, 5.0);
    q
}

fn session(id: &str, ingest: &str, frames: usize) -> SessionBatch {
    let session = SessionRecord {
        session_id: id.into(),
        source: format!("/data/{id}.mcap"),
        task: "tea_bag_placement".into(),
        operator: "op".into(),
        accepted: frames > 1,
        reject_reasons: if frames > 1 {
            vec![]
        } else {
            vec!["duration_s=0.100<2".into(), "truncated".into()]
        },
        quality: quality(frames),
        gripper_calibration_m: [0.1, 0.03],
        ingest_version: "test".into(),
        ingest_id: ingest.into(),
        ingested_at_ms: 1,
        task_segment_ns: Some([10, 20]),
        scene: None,
        grid_period_ns: Some(100_000_000),
        quality_limits: None,
        focal_length_px: None,
    };
    let frames = (0..frames)
        .map(|i| FrameRecord {
            frame_index: i as i32,
            t_ns: 1_000_000_000 + i as i64 * 100_000_000,
            chest: [i as f64, 0.0, 1.3, 1.0, 0.0, 0.0, 0.0],
            hand: [i as f64 + 0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
            rel: [0.1, 0.2, 0.4, 1.0, 0.0, 0.0, 0.0],
            base: [i as f64, 0.0, 0.0],
            gripper: if i == 0 { f64::NAN } else { 0.5 },
            chest_jpeg: vec![0xff, 0xd8, i as u8],
            hand_jpeg: vec![0xff, 0xd8],
            chest_image_dt_ms: 1.0,
            hand_image_dt_ms: -7.0,
        })
        .collect();
    SessionBatch {
        session,
        frames,
        images: None,
    }
}

#[test]
fn append_read_snapshot_time_travel() {
    let dir = tempfile::tempdir().unwrap();
    let cat = Catalog::open(dir.path()).unwrap();
    assert_eq!(cat.sessions(&At::Latest).unwrap().height(), 0);
    let out = cat
        .append(&[session("aaa", "run1", 5), session("bbb", "run1", 1)])
        .unwrap();
    assert_eq!(out.added, vec!["aaa", "bbb"]);
    let s = cat.sessions(&At::Latest).unwrap();
    assert_eq!(s.height(), 2);
    let frames = cat.frames(&At::Latest, Some("aaa"), true).unwrap();
    assert_eq!(frames.height(), 5);
    assert_eq!(
        frames.column("session_id").unwrap().str().unwrap().get(0),
        Some("aaa")
    );
    assert_eq!(
        frames
            .column("chest_jpeg")
            .unwrap()
            .binary()
            .unwrap()
            .get(2),
        Some(&[0xff, 0xd8, 2][..])
    );
    // NaN is stored as null.
    assert_eq!(frames.column("gripper").unwrap().null_count(), 1);

    // The same sessions again add nothing.
    let again = cat.append(&[session("aaa", "run2", 5)]).unwrap();
    assert!(again.added.is_empty());
    assert_eq!(again.skipped, vec!["aaa"]);

    let snap = cat.create_snapshot("v1").unwrap();
    assert!(matches!(
        cat.create_snapshot("v1"),
        Err(Error::SnapshotExists { .. })
    ));
    cat.append(&[session("ccc", "run3", 3)]).unwrap();
    assert_eq!(cat.sessions(&At::Latest).unwrap().height(), 3);
    let pinned = At::Snapshot("v1".into());
    assert_eq!(cat.sessions(&pinned).unwrap().height(), 2);
    assert_eq!(cat.frames(&pinned, None, false).unwrap().height(), 6);
    assert_eq!(cat.frames(&At::Latest, None, false).unwrap().height(), 9);
    assert_eq!(cat.snapshot("v1").unwrap().versions, snap.versions);
    let err = cat
        .sessions(&At::Snapshot("nope".into()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("nope"), "{err}");
    assert_eq!(cat.snapshots().unwrap().len(), 1);

    // Reopening sees the same catalog.
    let cat2 = Catalog::open(dir.path()).unwrap();
    assert_eq!(cat2.sessions(&At::Latest).unwrap().height(), 3);
}

#[test]
fn browsing_lists_filters_and_finds_a_session_by_a_prefix_of_its_id() {
    let dir = tempfile::tempdir().unwrap();
    let cat = Catalog::open(dir.path()).unwrap();
    cat.append(&[
        session("abc1", "run1", 5),
        session("abd2", "run1", 12),
        session("xyz3", "run1", 1),
    ])
    .unwrap();
    let all = cat
        .list_sessions(&At::Latest, &SessionFilter::default())
        .unwrap();
    assert_eq!(all.height(), 3);
    assert_eq!(all.get_column_names()[0].as_str(), "session_id");
    let rejected = SessionFilter {
        rejected: true,
        ..SessionFilter::default()
    };
    assert_eq!(
        cat.list_sessions(&At::Latest, &rejected).unwrap().height(),
        1
    );
    let other_task = SessionFilter {
        task: Some("book_placement".into()),
        ..SessionFilter::default()
    };
    assert_eq!(
        cat.list_sessions(&At::Latest, &other_task)
            .unwrap()
            .height(),
        0
    );

    assert_eq!(cat.find_session(&At::Latest, "abd").unwrap(), "abd2");
    assert_eq!(cat.find_session(&At::Latest, "xyz3").unwrap(), "xyz3");
    match cat.find_session(&At::Latest, "ab") {
        Err(Error::AmbiguousSession { matches, .. }) => assert_eq!(matches, ["abc1", "abd2"]),
        other => panic!("{other:?}"),
    }
    let e = cat.find_session(&At::Latest, "q").unwrap_err().to_string();
    assert!(e.contains("\"q\"") && e.contains("catalog ls"), "{e}");

    let o = cat.session_overview(&At::Latest, "abd", 10).unwrap();
    assert_eq!(o.session_id, "abd2");
    assert_eq!(
        (o.row.height(), o.summary.height(), o.head.height()),
        (1, 1, 10)
    );
    let frames = o.summary.column("frames").unwrap().get(0).unwrap();
    assert_eq!(frames.extract::<u32>(), Some(12));
}

/// NaN equals NaN here: the records hold NaN where the table holds null.
fn same_f64(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// Sessions, frames and a label set read back typed are the records written: the nulls of
/// nullable floats (a NaN anchor residual, an unknown gripper) come back as NaN, the task
/// segment and scene as written, JPEGs only when asked for.
#[test]
fn typed_reads_return_the_records_written() {
    use mumi_catalog::{LabelRecord, LabelSet, LabelSetHeader};
    let dir = tempfile::tempdir().unwrap();
    let cat = Catalog::open(dir.path()).unwrap();
    let mut with_scene = session("ccc", "run1", 3);
    with_scene.session.scene = Some("{\"seed\":7}".into());
    with_scene.session.task_segment_ns = None;
    with_scene.session.quality_limits = Some(
        [
            ("duration_s".to_string(), 6.0),
            ("sync_max_ms".to_string(), 12.5),
        ]
        .into_iter()
        .collect(),
    );
    with_scene.session.focal_length_px = Some([190.0, 92.4]);
    let written = [session("aaa", "run1", 4), with_scene];
    cat.append(&written).unwrap();

    let mut read = cat.session_records(&At::Latest).unwrap();
    read.sort_by(|a, b| a.session_id.cmp(&b.session_id));
    assert_eq!(read.len(), 2);
    for (r, w) in read.iter().zip(&written) {
        let w = &w.session;
        assert_eq!(
            (&r.session_id, &r.task, r.accepted, &r.reject_reasons),
            (&w.session_id, &w.task, w.accepted, &w.reject_reasons)
        );
        // Every metric reads back as written, the NaN one as NaN, counts as counts.
        for ((c, _, _, a), (_, _, _, b)) in r.quality.columns().iter().zip(w.quality.columns()) {
            assert!(same_f64(*a, b), "{c}: {a} vs {b}");
        }
        assert_eq!((r.task_segment_ns, &r.scene), (w.task_segment_ns, &w.scene));
        assert_eq!(r.grid_period_ns, w.grid_period_ns);
        assert_eq!(r.quality_limits, w.quality_limits);
        assert_eq!(r.focal_length_px, w.focal_length_px);
        assert_eq!(r.gripper_calibration_m, w.gripper_calibration_m);
    }

    let frames = cat.frame_records(&At::Latest, "aaa", true).unwrap();
    assert_eq!(frames.len(), 4);
    for (r, w) in frames.iter().zip(&written[0].frames) {
        assert_eq!(
            (r.frame_index, r.t_ns, r.chest, r.rel),
            (w.frame_index, w.t_ns, w.chest, w.rel)
        );
        assert_eq!((r.base, &r.chest_jpeg), (w.base, &w.chest_jpeg));
        assert!(same_f64(r.gripper, w.gripper));
    }
    let bare = cat.frame_records(&At::Latest, "aaa", false).unwrap();
    assert!(
        bare.iter()
            .all(|f| f.chest_jpeg.is_empty() && f.hand_jpeg.is_empty())
    );
    assert!(
        cat.frame_records(&At::Latest, "zzz", false)
            .unwrap()
            .is_empty()
    );

    let set = LabelSet {
        header: LabelSetHeader {
            name: "chest-v1".into(),
            variant: "chest".into(),
            snapshot: "s1".into(),
            snapshot_sessions_version: 1,
            snapshot_frames_version: 2,
            stats_json: "{}".into(),
            labeling_version: "test".into(),
            state_names: vec!["x".into(); 11],
            action_names: vec!["dx".into(); 11],
        },
        rows: (0..3)
            .map(|i| LabelRecord {
                session_id: "aaa".into(),
                frame_index: i,
                t_ns: i as i64 * 100,
                state: vec![i as f64; 11],
                delta_state: vec![0.5; 11],
                action: vec![-(i as f64); 11],
                valid: i < 2,
            })
            .collect(),
    };
    cat.append_label_set(&set).unwrap();
    assert_eq!(cat.label_set(&At::Latest, "chest-v1").unwrap(), set);
    assert!(matches!(
        cat.append_label_set(&set),
        Err(Error::LabelSetExists { .. })
    ));
    assert!(matches!(
        cat.label_set(&At::Latest, "nope"),
        Err(Error::NoLabelSet { .. })
    ));
}

/// One session's frames are read from its own partition alone: a damaged file of another
/// session does not break (or slow) its read, while a read of every session names the file.
#[test]
fn one_sessions_frames_come_from_its_partition_alone() {
    let dir = tempfile::tempdir().unwrap();
    let cat = Catalog::open(dir.path()).unwrap();
    cat.append(&[session("aaaa", "run", 4), session("bbbb", "run", 5)])
        .unwrap();
    let other = dir.path().join("frames").join("session_id=bbbb");
    for f in std::fs::read_dir(&other).unwrap() {
        std::fs::write(f.unwrap().path(), b"damaged").unwrap();
    }
    let mine = cat.frame_records(&At::Latest, "aaaa", false).unwrap();
    assert_eq!(mine.len(), 4);
    let e = cat
        .frames(&At::Latest, None, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("session_id=bbbb"), "{e}");
}
