#!/usr/bin/env bash
# The main job: install, reproduce the paper's Fig. 3 and Fig. 4 (figures, CSV, JSON, table),
# then evaluate the baselines and the shipped residual agents on every scenario (table, plots),
# and compute the physical limit under saturation. Each stage prints its wall-clock time.
# Output: results/reproduce/, results/evaluate/ and results/limits/
set -euo pipefail
cd "$(dirname "$0")/.."

stage() {  # stage NAME COMMAND...: run it, then print how long it took
    local name="$1"
    shift
    local t0=$SECONDS
    echo "== ${name}"
    "$@"
    echo "== ${name}: $((SECONDS - t0)) s"
}

stage install bash scripts/install.sh
stage reproduce python -m ctc_gym reproduce --out results/reproduce
stage evaluate python -m baselines.evaluate --out results/evaluate --jobs 2  # two worker processes
# MPC with one-step input blocks on the quadrotor's saturated task (too slow for every scenario)
stage mpc-block1 python -m baselines.evaluate --scenarios uav_saturated --policies mpc:block=1 \
    --out results/evaluate/mpc_block1
stage limits python -m baselines.limits --out results/limits --against results/evaluate/results.json \
    --against results/evaluate/mpc_block1/results.json
echo "== main job: ${SECONDS} s"
