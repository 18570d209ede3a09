#!/usr/bin/env bash
# The benchmarks behind BENCHMARKS.md (long; not part of ./build.sh test).
#
#   scripts/bench.sh           every benchmark, one after the other: the native ones
#                              (`facetwin bench all`: ROM evaluation, generic model, scan and CT
#                              fits, registration vs elastix, scenario solve and sweep, FE solver
#                              vs CalculiX, ROM training and validation), then the page in headless
#                              Chromium on WebGL2 and WebGPU beside the native evaluator, then the
#                              local server. One JSON report per benchmark and summary.json in
#                              out/bench (FACETWIN_BENCH_OUT to change it).
#   scripts/bench.sh ARGS...   `facetwin bench ARGS...`, e.g. `solver`, `register --halvings 1`,
#                              `all --only solver,register`, `all --list`.
#
# Run from a checkout with the sample data (`facetwin data where`), ccx, elastix, wasm-pack, node
# and Chromium (./build.sh deps installs them). A benchmark that fails is reported and the others
# still run; the exit code is then 1. Building is not part of the timed figures.
set -euo pipefail
cd "$(dirname "$0")/.."

OUT=${FACETWIN_BENCH_OUT:-out/bench}
BIN=target/release/facetwin

log() { printf '\n==> %s\n' "$*" >&2; }

cargo build --release --quiet --bin facetwin
if (($# > 0)); then
  exec "$BIN" bench "$@"
fi

# The page on each backend, beside the native evaluator on the same ROM in the same run
# (tests/e2e/e2e.mjs --bench-rom / --native-bench), then `facetwin bench import-page`.
page_bench() {
  # (Called in an `||` list, where `set -e` does not apply: every step says `|| return 1`.)
  local rom=$OUT/page-rom.ftr
  [[ -f $rom ]] || "$BIN" bench page-rom --out "$rom" || return 1
  log "page benchmark: release wasm package, the native evaluator, playwright-core"
  wasm-pack build --target web --release --out-dir pkg --no-typescript || return 1
  cargo build --release --quiet --example rom_bench || return 1
  if [[ ! -d tests/e2e/node_modules/playwright-core ]]; then
    (cd tests/e2e && npm ci --no-audit --no-fund --silent) || return 1
  fi
  local backend dir command
  for backend in webgl2 webgpu; do
    dir=$OUT/work/page-$backend
    rm -rf "$dir"
    command="node tests/e2e/e2e.mjs --bin $BIN --rom tests/data/web/fixture.ftr --bench-rom $rom --native-bench target/release/examples/rom_bench --out $dir --backend $backend"
    log "page benchmark on $backend: $command"
    $command || return 1
    "$BIN" bench import-page "$dir/e2e-bench.json" --out "$OUT" --command "$command" || return 1
  done
}

start=$(date +%s)
status=0
log "native benchmarks: facetwin bench all --out $OUT"
"$BIN" bench all --out "$OUT" || status=1
page_bench || { echo "bench: the page benchmark failed (see above)" >&2; status=1; }
log "local server: scripts/bench-server.sh"
BIN=$BIN scripts/bench-server.sh "$OUT" || { echo "bench: the server benchmark failed (see above)" >&2; status=1; }
"$BIN" bench summary --out "$OUT" --command "./build.sh bench" >/dev/null
log "every benchmark in $(($(date +%s) - start)) s (builds included); summary: $OUT/summary.json"
exit $status
