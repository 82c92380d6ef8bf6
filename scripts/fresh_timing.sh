#!/usr/bin/env bash
# The README's two commands as a new user meets them, timed: a fresh clone of this checkout's HEAD in a
# temporary folder, its own virtual environment, an empty mesh and texture cache (EDD_SIM_CACHE), an empty
# torch hub cache (TORCH_HOME: no ImageNet weights) and the demo's output folder new; pip's own cache and the
# machine's apt packages are left as the machine has them (on this project's machines torch and torchvision
# come from a local disk either way). Writes docs/results/fresh-timing.json (edd_sim/results.py) with each
# step's wall time, the demo's own per-step times and the suite's 30 slowest tests.
#
#   scripts/fresh_timing.sh                 # demo on seed 41 (no shipped figure uses it), then make test
#   SEED=7 SKIP_TEST=1 scripts/fresh_timing.sh
#   KEEP=/tmp/seed41.json scripts/fresh_timing.sh   # also keep the fresh seed's demo results file
#
# Run it on an idle machine: it takes as long as the three steps together (about half an hour on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
here=$(pwd)
SEED=${SEED:-41}
work=$(mktemp -d "${TMPDIR:-/tmp}/edd-sim-fresh.XXXXXX")
trap 'rm -rf "$work"' EXIT
git clone -q "$here" "$work/edd-sim"
cd "$work/edd-sim"
export EDD_SIM_CACHE="$work/cache" TORCH_HOME="$work/torch"
load_before=$(cut -d' ' -f1 /proc/loadavg)

t0=$SECONDS; make setup > "$work/setup.log" 2>&1 || { tail -40 "$work/setup.log"; exit 1; }
t1=$SECONDS; make demo OUT="$work/demo" SEED="$SEED" > "$work/demo.log" 2>&1 || { tail -40 "$work/demo.log"; exit 1; }
t2=$SECONDS; test_s=-1
[ -n "${KEEP:-}" ] && cp "$work/demo/results.json" "$KEEP"   # the fresh seed's demo figures, to look at
# The clone's own pages name this results file: write it (without the suite's time) and render them, so that
# the suite it runs next finds the figures consistent.
.venv/bin/python scripts/fresh_timing.py --load-before "$load_before" --seed "$SEED" --setup $((t1 - t0)) \
  --demo $((t2 - t1)) --test -1 --demo-results "$work/demo/results.json" --test-log /dev/null \
  --out docs/results/fresh-timing.json > /dev/null
.venv/bin/python scripts/figures.py render > /dev/null
if [ -z "${SKIP_TEST:-}" ]; then
  t3=$SECONDS
  PYTEST_ADDOPTS="--durations=30 -p no:cacheprovider" make test > "$work/test.log" 2>&1 || { tail -40 "$work/test.log"; exit 1; }
  test_s=$((SECONDS - t3))
fi
touch "$work/test.log"

# The clone's own code writes the file, so its commit and code digest are those of the code timed.
.venv/bin/python scripts/fresh_timing.py --load-before "$load_before" --seed "$SEED" \
  --setup $((t1 - t0)) --demo $((t2 - t1)) --test "$test_s" \
  --demo-results "$work/demo/results.json" --test-log "$work/test.log" --out "$here/docs/results/fresh-timing.json"
