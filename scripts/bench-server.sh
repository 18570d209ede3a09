#!/bin/bash
# The local server's figures for BENCHMARKS.md ("Local server (issue 7)"): CT volume read and slice
# latency, and the cancel latency of a running solve. Run from the repository root after
# `cargo build --release --bin facetwin`; needs curl, python3, bc and the sample data.
set -e
BIN=${BIN:-target/release/facetwin}
export FACETWIN_DATA=${FACETWIN_DATA:-$(cd ../shared/data 2>/dev/null && pwd)}
if [ ! -f "$FACETWIN_DATA/invesalius_cranium_ct_0051.nii.gz" ]; then
  echo "bench-server: the sample CT is not in '$FACETWIN_DATA'; set FACETWIN_DATA to the sample data folder" >&2
  exit 1
fi
SCRATCH=$(mktemp -d)
WS=$SCRATCH/ws
mkdir -p $SCRATCH/pkg
$BIN serve --port 0 --workspace $WS --www www --pkg $SCRATCH/pkg --json > $SCRATCH/serve.out 2>&1 &
PID=$!
trap "kill $PID; rm -rf $SCRATCH" EXIT
sleep 1
T=$(grep ^token: $SCRATCH/serve.out | cut -d' ' -f2)
P=$(head -1 $SCRATCH/serve.out | python3 -c 'import json,sys; print(json.load(sys.stdin)["port"])')
A="Authorization: Bearer $T"
U=http://127.0.0.1:$P
curl -s -H "$A" -H 'content-type: application/json' -d '{"name":"p1"}' $U/api/cases > /dev/null
curl -s -H "$A" -T $FACETWIN_DATA/invesalius_cranium_ct_0051.nii.gz $U/api/cases/p1/files/ct.nii.gz -w 'upload 7.8 MB: %{time_total} s\n' -o /dev/null
curl -s -H "$A" $U/api/volumes/p1/ct.nii.gz -w '\nfirst volume read: %{time_total} s\n'
for plane in axial coronal sagittal; do
  for i in 1 2 3 4 5 6 7 8 9 10; do
    curl -s -H "$A" "$U/api/slices/p1/ct.nii.gz?plane=$plane&index=$((30+i))&window=400&level=40" -o /dev/null -w '%{time_total}\n'
  done | sort -n | awk -v p=$plane '{a[NR]=$1} END {print p" slice: median "a[int((NR+1)/2)]" s, max "a[NR]" s"}'
done
curl -s -H "$A" -T examples/cheek-thread.json $U/api/cases/p1/files/scenario.json -o /dev/null
ID=$(curl -s -H "$A" -d '{"kind":"solve","case":"p1","scenario":"scenario.json"}' $U/api/jobs | python3 -c 'import json,sys; print(json.load(sys.stdin)["id"])')
START=$(date +%s.%N)
while ! curl -s -H "$A" $U/api/jobs/$ID | grep -q '"message":"solving'; do sleep 0.2; done
T1=$(date +%s.%N)
curl -s -H "$A" -X POST $U/api/jobs/$ID/cancel -o /dev/null
while ! curl -s -H "$A" $U/api/jobs/$ID | grep -q '"state":"cancelled"'; do sleep 0.05; done
T2=$(date +%s.%N)
echo "cheek-thread: first solver progress after $(echo "$T1 - $START" | bc) s; cancelled $(echo "$T2 - $T1" | bc) s after the request"
curl -s -H "$A" $U/api/jobs/$ID | head -c 400; echo
