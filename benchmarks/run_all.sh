#!/usr/bin/env bash
# Run every benchmark once an idle machine allows, keep each one's output, and render docs/benchmarks.md's table.
#
#   benchmarks/run_all.sh                  # wait (up to WAIT_S, default 1800 s) for load < MAX_LOAD (0.7)
#   FORCE=1 benchmarks/run_all.sh          # run now whatever the load (the table says the load it ran under)
#   ONLY="bench_viz bench_generate" benchmarks/run_all.sh
#
# Outputs: out/bench/logs/<benchmark>.log; each benchmark's results file docs/results/bench/*.json; the pages
# rendered from them (scripts/figures.py render).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
MAX_LOAD=${MAX_LOAD:-0.7}
WAIT_S=${WAIT_S:-1800}
LOGS=out/bench/logs
mkdir -p "$LOGS"

load1() { cut -d' ' -f1 /proc/loadavg; }
wait_idle() {
  local waited=0
  while [ -z "${FORCE:-}" ] && awk -v l="$(load1)" -v m="$MAX_LOAD" 'BEGIN { exit !(l >= m) }'; do
    if [ "$waited" -ge "$WAIT_S" ]; then
      echo "load $(load1) still >= $MAX_LOAD after ${WAIT_S}s: not running $1 (FORCE=1 runs it anyway)" >&2
      return 1
    fi
    sleep 30; waited=$((waited + 30))
  done
}

names=${ONLY:-$(cd benchmarks && ls bench_*.py | sed 's/\.py$//')}
for name in $names; do
  wait_idle "$name" || continue
  echo "== $name (load $(load1))"
  if nice -n 10 "$PY" "benchmarks/$name.py" 2>&1 | tee "$LOGS/$name.log.tmp"; then
    mv "$LOGS/$name.log.tmp" "$LOGS/$name.log"
  else
    echo "$name failed: its previous log (if any) is kept" >&2
    rm -f "$LOGS/$name.log.tmp"
  fi
done
"$PY" scripts/figures.py render
