#!/usr/bin/env bash
# The main job: install, reproduce the paper's Fig. 3 and Fig. 4 (figures, CSV, JSON) and print
# the table. Output: results/reproduce/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
python -m ctc_gym reproduce --out results/reproduce
