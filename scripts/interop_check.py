"""Outside readers read the catalog's Delta tables as they are (DESIGN.md §7).

    python3 scripts/interop_check.py CATALOG_ROOT

CATALOG_ROOT is a folder, or an `s3://bucket/prefix` URL read with the standard `AWS_*`
variables (`AWS_ENDPOINT_URL`, `AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`,
`AWS_ALLOW_HTTP`), as `mumi` reads it.

The Python `deltalake` package and Polars open every table and agree with the sessions'
own frame counts, and every frame they see belongs to a committed session (no orphan of a
killed ingest: `make interop-check` kills one and retries before this runs). The label set
`chest-v1` reads as the README shows: its one `label_sets` row, its `labels` rows through
the `build_id` join, its vectors as the columns `label_sets` names. Exits non-zero with the
reason on any mismatch.
"""
import os
import sys

import deltalake
import polars as pl

# Storage options for an object-store root: the AWS_* variables, as delta-rs names them.
OPTIONS: dict = {}


def read_delta(path: str, **kw) -> pl.DataFrame:
    return pl.read_delta(path, storage_options=OPTIONS or None, **kw)


def check_labels(root: str, sessions: pl.DataFrame) -> None:
    """The label set `chest-v1`: one header row, every row joined to it, named vectors."""
    sets = read_delta(f"{root}/label_sets")
    if sets.filter(pl.col("label_set") == "chest-v1").height != 1:
        sys.exit(f"interop: label_sets has {sets.height} rows, not one for chest-v1")
    labels = read_delta(f"{root}/labels", columns=["label_set", "build_id", "session_id", "frame_index", "action", "stats"])
    # The README's query, as printed there.
    one = sets.filter(pl.col("label_set") == "chest-v1").row(0, named=True)
    actions = (labels.join(sets.select("label_set", "build_id"), on=["label_set", "build_id"])
               .filter(pl.col("label_set") == "chest-v1")
               .with_columns(pl.col("action").list.to_struct(fields=one["action_names"]))
               .unnest("action"))
    if actions.height != labels.height or actions.height != one["frames"]:
        sys.exit(f"interop: {actions.height} of {labels.height} label rows join their set, label_sets says {one['frames']}")
    if labels["stats"].null_count() != labels.height:
        sys.exit("interop: labels rows repeat the set's stats")
    if one["action_names"][0] != "base_dx_m" or "gripper_target" not in actions.columns:
        sys.exit(f"interop: action names {one['action_names']}")
    accepted = sessions.filter(pl.col("accepted")).height
    if actions["session_id"].n_unique() != one["sessions"] or one["sessions"] != accepted:
        sys.exit(f"interop: label_sets says {one['sessions']} sessions, {accepted} are accepted")


def main(root: str) -> None:
    versions = {t: deltalake.DeltaTable(f"{root}/{t}", storage_options=OPTIONS or None).version() for t in ("sessions", "frames", "labels", "label_sets", "snapshots")}
    sessions = read_delta(f"{root}/sessions")
    frames = read_delta(f"{root}/frames", columns=["session_id", "ingest_id", "frame_index", "rel_x", "gripper", "accepted"])
    if sessions.height == 0:
        sys.exit("interop: no sessions")
    visible = frames.join(sessions.select(["session_id", "ingest_id"]), on=["session_id", "ingest_id"])
    if visible.height != frames.height:
        sys.exit(f"interop: {frames.height - visible.height} frames without their sessions row are visible")
    # Each frame carries its session's verdict: a reader can filter frames without the join.
    verdicts = visible.join(sessions.select(["session_id", pl.col("accepted").alias("session_accepted")]), on="session_id")
    wrong = verdicts.filter(pl.col("accepted") != pl.col("session_accepted")).height
    if wrong or verdicts["accepted"].null_count():
        sys.exit(f"interop: {wrong} frames' accepted differs from their session's")
    # The README's query, as printed there.
    readme = (pl.scan_delta(f"{root}/frames", storage_options=OPTIONS or None)
              .join(sessions.select("session_id", "ingest_id").lazy(), on=["session_id", "ingest_id"])
              .filter(pl.col("accepted"))
              .drop("chest_jpeg", "hand_jpeg")
              .collect())
    if readme.height != verdicts.filter(pl.col("session_accepted")).height:
        sys.exit(f"interop: the README's query finds {readme.height} accepted frames")
    check_labels(root, sessions)
    counts = dict(visible.group_by("session_id").len().iter_rows())
    for sid, n in sessions.select(["session_id", "n_frames"]).iter_rows():
        if counts.get(sid, 0) != n:
            sys.exit(f"interop: session {sid} has {counts.get(sid, 0)} frames, sessions says {n}")
    required = {"session_id", "source", "task", "accepted", "reject_reasons", "anchor_rms_mm_chest", "sync_max_ms", "ingest_version"}
    missing = required - set(sessions.columns)
    if missing:
        sys.exit(f"interop: sessions lacks {sorted(missing)}")
    print(f"interop: deltalake {deltalake.__version__} and polars {pl.__version__} read {sessions.height} sessions, "
          f"{frames.height} frames; table versions {versions}")


if __name__ == "__main__":
    if sys.argv[1].startswith("s3://"):
        OPTIONS.update({k: v for k, v in os.environ.items() if k.startswith("AWS_")})
    main(sys.argv[1])
