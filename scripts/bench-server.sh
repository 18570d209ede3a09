#!/bin/bash
# The local server's figures: upload and first read of the sample CT, slice latency per plane,
# and the latency of cancelling a running solve job. Writes the benchmark report OUT/server.json
# (OUT: the first argument, default out/bench) in the format of `facetwin bench` and prints it.
# Run from the repository root after `cargo build --release --bin facetwin`; needs curl, python3
# and the sample data (`facetwin data where`).
set -euo pipefail
OUT=${1:-out/bench}
BIN=${BIN:-target/release/facetwin}
CT=$("$BIN" data where 2>/dev/null | awk '$1 == "invesalius_cranium_ct_0051.nii.gz" { print $2 }' || true)
if [[ -z "$CT" && -n "${FACETWIN_DATA:-}" ]]; then CT=$FACETWIN_DATA/invesalius_cranium_ct_0051.nii.gz; fi
if [[ ! -f "$CT" ]]; then
  echo "bench-server: the sample CT invesalius_cranium_ct_0051.nii.gz is not found; run facetwin data fetch or set FACETWIN_DATA" >&2
  exit 1
fi
mkdir -p "$OUT"
SCRATCH=$(mktemp -d)
mkdir -p "$SCRATCH/pkg"
started=$(date -u +%Y-%m-%dT%H:%M:%SZ)
t0=$(date +%s.%N)
"$BIN" serve --port 0 --workspace "$SCRATCH/ws" --www www --pkg "$SCRATCH/pkg" --json >"$SCRATCH/serve.out" 2>&1 &
PID=$!
trap 'kill $PID 2>/dev/null; rm -rf "$SCRATCH"' EXIT
for _ in $(seq 100); do grep -q '^token:' "$SCRATCH/serve.out" && break; sleep 0.1; done
T=$(grep '^token:' "$SCRATCH/serve.out" | cut -d' ' -f2)
P=$(head -1 "$SCRATCH/serve.out" | python3 -c 'import json,sys; print(json.load(sys.stdin)["port"])')
A="Authorization: Bearer $T"
U=http://127.0.0.1:$P
curl -sf -H "$A" -H 'content-type: application/json' -d '{"name":"p1"}' "$U/api/cases" >/dev/null
upload=$(curl -sf -H "$A" -T "$CT" "$U/api/cases/p1/files/ct.nii.gz" -w '%{time_total}' -o /dev/null)
volume=$(curl -sf -H "$A" "$U/api/volumes/p1/ct.nii.gz" -w '%{time_total}' -o /dev/null)
slices=""
for plane in axial coronal sagittal; do
  for i in $(seq 1 10); do
    t=$(curl -sf -H "$A" "$U/api/slices/p1/ct.nii.gz?plane=$plane&index=$((30 + i))&window=400&level=40" -o /dev/null -w '%{time_total}')
    slices="$slices $plane:$t"
  done
done
curl -sf -H "$A" -T examples/cheek-thread.json "$U/api/cases/p1/files/scenario.json" -o /dev/null
ID=$(curl -sf -H "$A" -d '{"kind":"solve","case":"p1","scenario":"scenario.json"}' "$U/api/jobs" | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
# Polls the job until its JSON matches PATTERN, every STEP seconds, for at most 300 s.
wait_for_job() {
  local pattern=$1 step=$2 deadline=$(($(date +%s) + 300))
  until curl -sf -H "$A" "$U/api/jobs/$ID" | grep -q "$pattern"; do
    if (($(date +%s) > deadline)); then
      echo "bench-server: job $ID never showed $pattern within 300 s" >&2
      exit 1
    fi
    sleep "$step"
  done
}
job_start=$(date +%s.%N)
wait_for_job '"message":"solving' 0.2
progress=$(date +%s.%N)
curl -sf -H "$A" -X POST "$U/api/jobs/$ID/cancel" -o /dev/null
wait_for_job '"state":"cancelled"' 0.05
cancelled=$(date +%s.%N)
t1=$(date +%s.%N)
COMMIT=$(git rev-parse HEAD 2>/dev/null || echo unknown)
if [[ -n "$(git status --porcelain --untracked-files=no 2>/dev/null)" ]]; then COMMIT="$COMMIT-dirty"; fi
python3 - "$OUT/server.json" <<EOF
import json, sys
slices = {}
for item in "$slices".split():
    plane, t = item.split(":")
    slices.setdefault(plane, []).append(float(t) * 1000)
def fig(name, unit, value):
    return {"name": name, "unit": unit, "value": value, "peer": None, "peer_value": None, "ratio": None}
figures = [
    fig("upload of the 7.8 MB sample CT (PUT, type check included)", "s", float("$upload")),
    fig("first GET /api/volumes (read and inflate the 256 x 256 x 108 CT)", "s", float("$volume")),
]
for plane, times in slices.items():
    times.sort()
    figures.append(fig(f"{plane} slice through window/level, median of 10", "ms", times[len(times) // 2]))
    figures.append(fig(f"{plane} slice, largest of 10", "ms", times[-1]))
figures.append(fig("cheek-thread solve job: first solver progress after POST /api/jobs", "s", $progress - $job_start))
figures.append(fig("cancel latency of the running solve (request to state cancelled)", "s", $cancelled - $progress))
report = {
    "benchmark": "server", "about": "facetwin serve --workspace on loopback: CT upload and read, slice latency, cancel latency of a solve job",
    "commands": ["scripts/bench-server.sh $OUT"], "commit": "$COMMIT", "started_utc": "$started",
    "wall_seconds": $t1 - $t0, "error": None, "figures": figures, "details": {"slices_ms": slices},
}
text = json.dumps(report, indent=2)
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(text)
import os
os.replace(sys.argv[1] + ".tmp", sys.argv[1])
print(text)
EOF
