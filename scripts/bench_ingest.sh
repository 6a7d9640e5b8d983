#!/usr/bin/env bash
# Ingest throughput, one run: the same simulated sessions ingested by 1, 2 and 4 concurrent
# shard workers (`mumi bench ingest`) into a local folder and into SeaweedFS (`weed mini`,
# installed by scripts/setup.sh) on loopback ports.
#   usage: scripts/bench_ingest.sh MUMI OUT_DIR [SESSIONS] [SECONDS] [WORKERS]
# Each worker count runs on the local folder, then on S3, so the two stores see the machine
# in the same state; the lines go to OUT_DIR/bench-ingest.txt, the local catalogs stay in
# OUT_DIR (the S3 ones go with the server's data folder, OUT_DIR/weed-data).
set -euo pipefail
mumi=$1
out=$2
sessions=${3:-16}
seconds=${4:-8}
workers=${5:-1,2,4}
weed=${MUMI_WEED:-$HOME/.cache/mumi/seaweedfs/4.48/weed}
[ -x "$weed" ] || { echo "no SeaweedFS at $weed: run scripts/setup.sh" >&2; exit 1; }
mkdir -p "$out"
out=$(cd "$out" && pwd)
src="$out/sessions-$sessions-$seconds"
if [ ! -d "$src" ]; then
  "$mumi" simulate --out "$src.part" --sessions "$sessions" --seed 71 --seconds "$seconds" >/dev/null
  mv "$src.part" "$src"
fi
echo "sessions: $sessions of $seconds s, $(du -sh "$src" | cut -f1) of MCAP in $src"

# Free loopback ports for every SeaweedFS service, asked of the kernel.
read -r -a ports < <(python3 -c '
import socket
ss = [socket.socket() for _ in range(11)]
for s in ss: s.bind(("127.0.0.1", 0))
print(" ".join(str(s.getsockname()[1]) for s in ss))
for s in ss: s.close()')
data="$out/weed-data"
rm -rf "$data" && mkdir -p "$data"
cat > "$out/s3.json" <<'JSON'
{"identities":[{"name":"bench","credentials":[{"accessKey":"bench","secretKey":"bench-secret"}],"actions":["Admin","Read","Write","List","Tagging"]}]}
JSON
"$weed" mini -dir="$data" -ip=127.0.0.1 -ip.bind=127.0.0.1 \
  -s3.port="${ports[0]}" -s3.port.grpc="${ports[1]}" -master.port="${ports[2]}" \
  -master.port.grpc="${ports[3]}" -volume.port="${ports[4]}" -volume.port.grpc="${ports[5]}" \
  -filer.port="${ports[6]}" -filer.port.grpc="${ports[7]}" -admin.port="${ports[8]}" \
  -admin.port.grpc="${ports[9]}" -s3.port.iceberg=0 -s3.port.lance=0 -webdav=false \
  -admin.ui=false -s3.config="$out/s3.json" -bucket=bench >"$out/weed.log" 2>&1 &
weed_pid=$!
trap 'kill $weed_pid 2>/dev/null; wait $weed_pid 2>/dev/null || true' EXIT
export AWS_ACCESS_KEY_ID=bench AWS_SECRET_ACCESS_KEY=bench-secret AWS_REGION=us-east-1 \
  AWS_ENDPOINT_URL="http://127.0.0.1:${ports[0]}" AWS_ALLOW_HTTP=true
# Up when a catalog command gets as far as finding no catalog; at most 60 s.
for _ in $(seq 120); do
  kill -0 $weed_pid 2>/dev/null || { echo "SeaweedFS exited: see $out/weed.log" >&2; exit 1; }
  probe=$("$mumi" catalog --catalog s3://bench/probe ls 2>&1 || true)
  if [[ $probe == *"no catalog at"* ]]; then up=1; break; fi
  sleep 0.5
done
[ "${up:-}" = 1 ] || { echo "SeaweedFS did not answer in 60 s: see $out/weed.log" >&2; exit 1; }

nproc_=$(nproc)
cpu=$(grep -m1 "model name" /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')
{
  echo "machine: $cpu, $nproc_ cores; sessions: $sessions of $seconds s from mumi simulate"
  IFS=, read -r -a counts <<<"$workers"
  for n in "${counts[@]}"; do
    echo "local folder: $("$mumi" bench ingest --catalog "$out/local" --workers "$n" "$src")"
    echo "SeaweedFS 4.48 on loopback: $("$mumi" bench ingest --catalog s3://bench/run --workers "$n" "$src")"
  done
} | tee "$out/bench-ingest.txt"
