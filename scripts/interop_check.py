"""Outside readers read the catalog's Delta tables as they are (DESIGN.md §7).

    python3 scripts/interop_check.py CATALOG_ROOT

The Python `deltalake` package and Polars open every table and agree with the sessions'
own frame counts, and every frame they see belongs to a committed session (no orphan of a
killed ingest: `make interop-check` kills one and retries before this runs). Exits non-zero
with the reason on any mismatch.
"""
import sys

import deltalake
import polars as pl


def main(root: str) -> None:
    versions = {t: deltalake.DeltaTable(f"{root}/{t}").version() for t in ("sessions", "frames", "snapshots")}
    sessions = pl.read_delta(f"{root}/sessions")
    frames = pl.read_delta(f"{root}/frames", columns=["session_id", "ingest_id", "frame_index", "rel_x", "gripper", "accepted"])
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
    readme = (pl.scan_delta(f"{root}/frames")
              .join(sessions.select("session_id", "ingest_id").lazy(), on=["session_id", "ingest_id"])
              .filter(pl.col("accepted"))
              .drop("chest_jpeg", "hand_jpeg")
              .collect())
    if readme.height != verdicts.filter(pl.col("session_accepted")).height:
        sys.exit(f"interop: the README's query finds {readme.height} accepted frames")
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
    main(sys.argv[1])
