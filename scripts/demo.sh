#!/usr/bin/env bash
# The main job on the embedded defaults: `make demo` runs this after building `mumi`.
#   scripts/demo.sh MUMI_BINARY OUT_DIR
# Stage by stage it leaves everything under OUT_DIR; a stage whose inputs have not changed
# since its last run is skipped, so re-running is fast.
set -euo pipefail
mumi=${1:?usage: demo.sh MUMI_BINARY OUT_DIR}
out=${2:?usage: demo.sh MUMI_BINARY OUT_DIR}
mkdir -p "$out"

# Stage 1: the synthetic capture rig — one session of each of the paper's four tasks.
sessions="$out/sessions"
sim_args=(--sessions 4 --seed 0)
stamp="simulate ${sim_args[*]} $(stat -c %s-%Y "$mumi")"
if [ "$(cat "$sessions/.done" 2>/dev/null)" != "$stamp" ]; then
    rm -rf "$sessions"
    echo "== simulate: four sessions, one per task"
    "$mumi" simulate --out "$sessions" "${sim_args[@]}"
    echo "$stamp" > "$sessions/.done"
else
    echo "== simulate: up to date"
fi
echo
echo "Sessions in $sessions:"
for f in "$sessions"/*.mcap; do
    printf '  %-58s %8s bytes   truth: %s\n' "$(basename "$f")" "$(stat -c %s "$f")" "$(basename "${f%.mcap}").truth.csv"
done

# Stage 2: ingest into the catalog (skips sessions already there), snapshot, report.
catalog="$out/catalog"
echo
ingest_stamp="$stamp ingest $(stat -c %s-%Y "$mumi")"
if [ "$(cat "$catalog/.done" 2>/dev/null)" != "$ingest_stamp" ]; then
    rm -rf "$catalog"
    echo "== ingest: anchoring, decoupling, 10 Hz assembly, quality gate -> $catalog"
    "$mumi" ingest --catalog "$catalog" --rrd "$out/ingest.rrd" "$sessions"
    echo "$ingest_stamp" > "$catalog/.done"
else
    echo "== ingest: up to date"
fi
snapshot="demo"
if ! "$mumi" catalog --catalog "$catalog" snapshot ls | grep -q "^$snapshot "; then
    "$mumi" catalog --catalog "$catalog" snapshot create "$snapshot"
fi
echo
"$mumi" catalog --catalog "$catalog" ls --snapshot "$snapshot"

# Stage 3: labels (chest-relative, the paper's) from the snapshot, pinned by a second one.
if ! "$mumi" catalog --catalog "$catalog" labels | grep -qx "demo-chest"; then
    echo
    echo "== label: decoupled 11-D actions from snapshot $snapshot"
    "$mumi" label --catalog "$catalog" --snapshot "$snapshot" --frame chest --name demo-chest
    "$mumi" catalog --catalog "$catalog" snapshot create demo-labels
fi
"$mumi" catalog --catalog "$catalog" report --snapshot "$snapshot" --out "$out/report.html"

# Stage 4: train the tiny preset on the pinned labels (minutes on 2 cores), evaluate offline.
run="$out/run-tiny"
if [ ! -f "$run/model.safetensors" ] || [ "$(cat "$run/.done" 2>/dev/null)" != "$ingest_stamp" ]; then
    rm -rf "$run"
    echo
    echo "== train: tiny preset on snapshot demo-labels, label set demo-chest -> $run"
    "$mumi" train --catalog "$catalog" --snapshot demo-labels --labels demo-chest \
        --preset tiny --out "$run" --rrd "$out/train.rrd"
    echo "$ingest_stamp" > "$run/.done"
else
    echo
    echo "== train: up to date ($run)"
fi
echo
"$mumi" eval offline --run "$run"
"$mumi" bench policy --run "$run" --iters 10

# Stage 5: the trained policy closed loop on the simulated robot (asynchronous execution,
# state matching, safety filter), and the replay of a demonstration through the same
# executor at the paper's 142 ms latency.
echo
echo "== deploy: tiny run on the simulated robot, turn_off_the_light, 2 episodes"
"$mumi" deploy sim --run "$run" --task turn_off_the_light --episodes 2 --max-s 30 \
    --rrd "$out/deploy.rrd" --summary "$out/deploy.json"
session=$("$mumi" catalog --catalog "$catalog" ls --snapshot "$snapshot" --json \
    | python3 -c 'import json,sys; print(json.load(sys.stdin)[0]["session_id"])' 2>/dev/null || true)
if [ -n "$session" ]; then
    echo
    echo "== deploy: replay of session $session at 142 ms, state matching vs none"
    "$mumi" deploy sim --catalog "$catalog" --policy "replay:$session" --labels demo-chest \
        --latency-ms 142 --matching state --summary "$out/replay-state.json" | tail -1
    "$mumi" deploy sim --catalog "$catalog" --policy "replay:$session" --labels demo-chest \
        --latency-ms 142 --matching none --summary "$out/replay-none.json" | tail -1
fi
echo
echo "Browse: $mumi catalog --catalog $catalog show <session-id>"
echo "Report: $out/report.html"
echo "Rerun:  rerun $out/ingest.rrd $out/train.rrd $out/deploy.rrd   (viewer 0.36.3)"
