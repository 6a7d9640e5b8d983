#!/usr/bin/env bash
# The main job on the embedded defaults: `make demo` runs this after building `mumi`.
#   scripts/demo.sh MUMI_BINARY OUT_DIR
# From synthetic demonstrations to a policy that switches the light off on the simulated
# robot, under 30 minutes of a 2-core machine. Stage by stage it leaves everything under
# OUT_DIR; a stage whose inputs have not changed since its last run is skipped, so re-running
# is fast.
set -euo pipefail
mumi=${1:?usage: demo.sh MUMI_BINARY OUT_DIR}
out=${2:?usage: demo.sh MUMI_BINARY OUT_DIR}
mkdir -p "$out"
task=turn_off_the_light
demos=${DEMO_SESSIONS:-50}
episodes=${DEMO_EPISODES:-20}

# Stage 1: the synthetic capture rig — demonstrations of one task (the paper trains one
# network per task) and one session of each of the four, at 320x200 (what the policy's 64²
# images need; ingest anchors at this size as at 640x400).
sessions="$out/sessions"
size=(--width 320 --height 200)
stamp="simulate $demos $task ${size[*]} $(stat -c %s-%Y "$mumi")"
if [ "$(cat "$sessions/.done" 2>/dev/null)" != "$stamp" ]; then
    rm -rf "$sessions"
    echo "== simulate: $demos demonstrations of $task, one session of each task"
    "$mumi" simulate --out "$sessions" --task "$task" --sessions "$demos" --seed 100 "${size[@]}" | tail -1
    "$mumi" simulate --out "$sessions" --sessions 4 --seed 0 "${size[@]}"
    echo "$stamp" > "$sessions/.done"
else
    echo "== simulate: up to date"
fi
echo
echo "Sessions in $sessions: $(ls "$sessions"/*.mcap | wc -l) MCAP files, each with its truth (*.truth.csv, *.truth.json)"

# Stage 2: ingest into the catalog (skips sessions already there), snapshot, report.
catalog="$out/catalog"
echo
ingest_stamp="$stamp ingest $(stat -c %s-%Y "$mumi")"
if [ "$(cat "$catalog/.done" 2>/dev/null)" != "$ingest_stamp" ]; then
    rm -rf "$catalog"
    echo "== ingest: anchoring, decoupling, 10 Hz assembly, quality gate -> $catalog"
    "$mumi" ingest --catalog "$catalog" --rrd "$out/ingest.rrd" "$sessions" | tail -1
    echo "$ingest_stamp" > "$catalog/.done"
else
    echo "== ingest: up to date"
fi
snapshot="demo"
if ! "$mumi" catalog --catalog "$catalog" snapshot ls --json | grep -q "\"name\": \"$snapshot\""; then
    "$mumi" catalog --catalog "$catalog" snapshot create "$snapshot"
fi
echo
"$mumi" catalog --catalog "$catalog" ls --snapshot "$snapshot" | tail -6

# Stage 3: labels (chest-relative, the paper's) of the task's sessions, pinned by a second
# snapshot; and of every session, for the replays.
if ! "$mumi" catalog --catalog "$catalog" labels --json | grep -q '"name": "demo-chest"'; then
    echo
    echo "== label: decoupled 11-D actions from snapshot $snapshot"
    "$mumi" label --catalog "$catalog" --snapshot "$snapshot" --frame chest --name demo-light --task "$task"
    "$mumi" label --catalog "$catalog" --snapshot "$snapshot" --frame chest --name demo-chest
    "$mumi" catalog --catalog "$catalog" snapshot create demo-labels
fi
"$mumi" catalog --catalog "$catalog" report --snapshot "$snapshot" --out "$out/report.html"

# Stage 4: the `sim` preset on the task's labels (5000 steps, ~20 minutes on 2 cores).
run="$out/run-sim"
if [ ! -f "$run/model.safetensors" ] || [ "$(cat "$run/.done" 2>/dev/null)" != "$ingest_stamp" ]; then
    rm -rf "$run"
    echo
    echo "== train: sim preset on snapshot demo-labels, label set demo-light -> $run"
    "$mumi" train --catalog "$catalog" --snapshot demo-labels --labels demo-light \
        --preset sim --out "$run" --rrd "$out/train.rrd" | grep -v "^epoch"
    echo "$ingest_stamp" > "$run/.done"
else
    echo
    echo "== train: up to date ($run)"
fi
echo
"$mumi" eval offline --run "$run"
"$mumi" bench policy --run "$run" --iters 10

# Stage 5: closed loop on the simulated robot at the paper's 142 ms latency with state
# matching: the learned policy from randomised starts (10 cm, ±15°), then every recorded
# demonstration replayed in its own scene through the same executor. The policy runs the
# simulation recipe BENCHMARKS.md measured best: a new chunk spliced in as soon as the last
# lands (`--executed 2`), each the step-by-step mean of 8 draws from one observation.
echo
echo "== deploy: the learned policy, $task, $episodes episodes from randomised starts"
"$mumi" deploy sim --run "$run" --episodes "$episodes" --seed 1000 --latency-ms 142 \
    --executed 2 --draws 8 --consensus mean \
    --rrd "$out/deploy.rrd" --summary "$out/deploy.json" | grep -E "^(episode|[0-9]+ episodes|  failed|  failure)"
echo
echo "== deploy: replay of every demonstration in its own scene"
"$mumi" deploy sim --catalog "$catalog" --policy replay:all --labels demo-chest \
    --latency-ms 142 --matching state --summary "$out/replay.json" | tail -3
echo
echo "Browse: $mumi catalog --catalog $catalog show <session-id>"
echo "Report: $out/report.html"
echo "Rerun:  rerun $out/ingest.rrd $out/train.rrd $out/deploy.rrd   (viewer 0.36.3)"
