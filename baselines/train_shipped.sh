#!/usr/bin/env bash
# Train the shipped residual agents again: each is the command in baselines/models/<name>/command.txt
# (PPO, configs/train/ppo.yaml; the cart-pole's: the seed the multi-seed sweep
# configs/sweeps/shipped.yaml selected; every other system's: seed 0, one run), two at a time,
# resumable: rerunning continues every run from its newest checkpoint (--resume).
# Logs: runs/<run>/train.log. Ship a result with
#   python -m baselines.ship runs/ppo_paper_s3 --as paper
set -euo pipefail
cd "$(dirname "$0")/.."
run() {
  local out=$1
  shift
  mkdir -p "$out"
  python -m baselines.train_residual "$@" --out "$out" --resume --no-progress > "$out/train.log" 2>&1
}
run runs/ppo_paper_s3 --algo ppo --scenario paper --timesteps 1000000 --seed 3 &
run runs/ppo_random_moves_s1 --algo ppo --scenario random_moves --timesteps 1000000 --seed 1 &
wait
run runs/ppo_payload_heavy_s1 --algo ppo --scenario payload_heavy --timesteps 2000000 --seed 1 &
run runs/ppo_friction_s0 --algo ppo --scenario friction --timesteps 2000000 --seed 0 &
wait
run runs/ppo_paper_saturated_s3 --algo ppo --scenario paper_saturated --timesteps 3000000 --seed 3 &
run runs/ppo_hard_s0 --algo ppo --scenario hard --timesteps 2000000 --seed 0 --env-kwargs '{residual_scale: 3.0}' &
wait
# The generalist trains on from the shipped random_moves agent (init_from in ppo.yaml's randomized block).
run runs/ppo_randomized_s2 --algo ppo --scenario randomized --timesteps 100000 --seed 2 &
wait
# Every other system's agent: a specialist on the nominal task first (not shipped), then trained on
# from it on the system's randomized scenario (init_from: runs/ppo_<system>_s0 in ppo.yaml).
run runs/ppo_crane_s0 --algo ppo --scenario crane --timesteps 300000 --seed 0 &
run runs/ppo_uav_s0 --algo ppo --scenario uav --timesteps 300000 --seed 0 &
wait
run runs/ppo_crane_randomized_s0 --algo ppo --scenario crane_randomized --timesteps 100000 --seed 0 &
run runs/ppo_uav_randomized_s0 --algo ppo --scenario uav_randomized --timesteps 100000 --seed 0 &
wait
run runs/ppo_shaft_s0 --algo ppo --scenario shaft --timesteps 600000 --seed 0 &
run runs/ppo_acroboter_s0 --algo ppo --scenario acroboter --timesteps 300000 --seed 0 &
wait
run runs/ppo_shaft_randomized_s0 --algo ppo --scenario shaft_randomized --timesteps 100000 --seed 0 &
run runs/ppo_acroboter_randomized_s0 --algo ppo --scenario acroboter_randomized --timesteps 100000 --seed 0 &
wait
