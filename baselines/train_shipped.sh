#!/usr/bin/env bash
# Train the shipped residual agents (PPO, seed 0, 2M steps each), two at a time, resumable:
# rerunning continues every run from its latest checkpoint. Logs: runs/<run>/train.log.
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${STEPS:-2000000}
run() {
  local scen=$1
  mkdir -p "runs/ppo_${scen}_s0"
  python -m baselines.train_residual --algo ppo --scenario "$scen" --timesteps "$STEPS" --seed 0 \
    --out "runs/ppo_${scen}_s0" --resume --no-progress > "runs/ppo_${scen}_s0/train.log" 2>&1
}
run paper_saturated & run payload_heavy & wait
run friction & run hard & wait
