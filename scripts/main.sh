#!/usr/bin/env bash
# The main job: install, reproduce the paper's Fig. 3 and Fig. 4 (figures, CSV, JSON, table),
# then evaluate the baselines and the shipped residual agents on every scenario (table, plots),
# and compute the physical limit under saturation.
# Output: results/reproduce/, results/evaluate/ and results/limits/
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
python -m ctc_gym reproduce --out results/reproduce
python -m baselines.evaluate --out results/evaluate
python -m baselines.limits --out results/limits
