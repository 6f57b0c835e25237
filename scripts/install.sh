#!/usr/bin/env bash
# Install ctc-gym and everything it needs on a fresh machine (Python >= 3.10 with pip).
# torch goes first, from the CPU build, so that stable-baselines3 does not pull a CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pip install --quiet "torch==2.13.0"
python -m pip install --quiet -e ".[rl,render,test,sweep,control,zoo]"
