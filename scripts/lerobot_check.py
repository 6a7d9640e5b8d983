"""LeRobot itself loads a `mumi export lerobot` dataset, offline, and it holds what the catalog holds.

    python3 scripts/lerobot_check.py DATASET CATALOG

Checks, with the `lerobot` package's own `LeRobotDataset` (and its video decoder):
- the dataset loads from its folder with no network (HF_HUB_OFFLINE), its episode and frame
  counts and fps are info.json's;
- every frame's `action`, `observation.state` and `observation.delta_state` equal the label
  set's rows (read from the catalog's Delta table with the `deltalake` package) in float32;
- timestamps step by 1/fps within each episode and every episode's tasks are its session's;
- action chunks of the policy's horizon come through `delta_timestamps`, padded at an
  episode's end;
- camera frames decode at the timestamps asked (every frame of the first two episodes, the
  first, middle and last of every other) and match the catalog's JPEGs to within MPEG-4's
  loss (mean absolute difference, 0-255 scale).
Prints the figures; exits non-zero with the reason on any mismatch.
"""
import io
import json
import os
import sys
import time

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import polars as pl  # noqa: E402
from PIL import Image  # noqa: E402


def fail(msg: str) -> None:
    sys.exit(f"lerobot check: {msg}")


def main(root: str, catalog: str) -> None:
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.load(open(f"{root}/meta/info.json"))
    mumi = info["mumi"]
    started = time.time()
    ds = LeRobotDataset("mumi/export", root=root, video_backend="torchcodec")
    load_s = time.time() - started
    if ds.num_episodes != info["total_episodes"] or ds.num_frames != info["total_frames"] or len(ds) != ds.num_frames:
        fail(f"{ds.num_episodes} episodes / {ds.num_frames} frames, info.json says {info['total_episodes']} / {info['total_frames']}")
    if ds.fps != info["fps"]:
        fail(f"fps {ds.fps}, info.json {info['fps']}")

    # The label set's rows as the catalog has them, in the export's episode order.
    labels = pl.read_delta(f"{catalog}/labels").filter(pl.col("label_set") == mumi["label_set"])
    order = {sid: i for i, sid in enumerate(mumi["sessions"])}
    labels = labels.with_columns(pl.col("session_id").replace_strict(order, default=None).alias("episode"))
    if labels["episode"].null_count():
        fail("the label set has sessions the export lacks")
    labels = labels.sort(["episode", "frame_index"])
    hf = ds.hf_dataset.with_format("numpy")
    for key, column in (("action", "action"), ("observation.state", "state"), ("observation.delta_state", "delta_state")):
        got = np.stack(hf[key])
        want = np.array(labels[column].to_list(), dtype=np.float32)
        if got.shape != want.shape or not np.array_equal(got, want):
            diff = np.abs(got - want).max() if got.shape == want.shape else got.shape
            fail(f"{key} differs from the label set's {column}: {diff}")
    ts = np.array(hf["timestamp"], dtype=np.float64)
    ep = np.array(hf["episode_index"])
    for e in range(ds.num_episodes):
        t = ts[ep == e]
        if not np.allclose(np.diff(t), 1.0 / ds.fps, atol=1e-5) or abs(t[0]) > 1e-6:
            fail(f"episode {e}: timestamps do not step by 1/fps from 0")

    # Frames decode at their timestamps and look like the catalog's JPEGs.
    frames = pl.read_delta(f"{catalog}/frames", columns=["session_id", "frame_index", "chest_jpeg", "hand_jpeg"])
    episodes = ds.meta.episodes
    checked, worst = 0, 0.0
    started = time.time()
    for e in range(ds.num_episodes):
        lo, hi = episodes[e]["dataset_from_index"], episodes[e]["dataset_to_index"]
        picks = range(lo, hi) if e < 2 else sorted({lo, (lo + hi) // 2, hi - 1})
        sid = mumi["sessions"][e]
        rows = labels.filter(pl.col("episode") == e)["frame_index"].to_list()
        jpegs = frames.filter(pl.col("session_id") == sid)
        by_frame = {r["frame_index"]: r for r in jpegs.iter_rows(named=True)}
        for i in picks:
            item = ds[i]
            if item["task"] != ds.meta.episodes[e]["tasks"][0]:
                fail(f"frame {i}: task {item['task']!r}")
            src = by_frame[rows[i - lo]]
            for cam in ("chest", "hand"):
                got = item[f"observation.images.{cam}"].numpy()  # C, H, W in [0, 1]
                want = np.asarray(Image.open(io.BytesIO(src[f"{cam}_jpeg"])).convert("RGB"), dtype=np.float32) / 255.0
                if got.shape != want.transpose(2, 0, 1).shape:
                    fail(f"frame {i} {cam}: shape {got.shape}, the catalog's {want.shape}")
                mad = float(np.abs(got - want.transpose(2, 0, 1)).mean() * 255.0)
                worst = max(worst, mad)
                if mad > 8.0:
                    fail(f"frame {i} {cam}: mean absolute difference {mad:.1f} of 255 from the catalog's JPEG")
            checked += 1
    decode_s = time.time() - started

    # Training-ready: the policy's action chunks (T_p = 16 steps) through delta_timestamps,
    # padded past an episode's end as LeRobot pads.
    horizon = 16
    chunked = LeRobotDataset("mumi/export", root=root, video_backend="torchcodec",
                             delta_timestamps={"action": [k / ds.fps for k in range(horizon)]})
    last = chunked.meta.episodes[0]["dataset_to_index"] - 1
    item = chunked[last]
    if tuple(item["action"].shape) != (horizon, 11) or not bool(item["action_is_pad"][1:].all()):
        fail(f"an action chunk at an episode's end: {tuple(item['action'].shape)}, pads {item['action_is_pad']}")
    print(
        f"lerobot check: lerobot {lerobot.__version__} loaded {ds.num_episodes} episodes, {ds.num_frames} frames "
        f"at {ds.fps} Hz offline in {load_s:.1f} s; actions, states and histories equal the label set's "
        f"{mumi['label_set']!r}; {horizon}-step action chunks through delta_timestamps; {checked} frames x 2 cameras decoded at their timestamps in {decode_s:.1f} s, "
        f"worst mean absolute difference {worst:.2f}/255 from the catalog's JPEGs"
    )


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
