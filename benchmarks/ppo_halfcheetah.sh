#!/usr/bin/env bash
# PPO on HalfCheetah-v5 for 1M env steps (rl-zoo's tuned recipe: conf/tuned/ppo_halfcheetah.yaml),
# pinned to one core so that it can run in the background beside other work:
#     bash benchmarks/ppo_halfcheetah.sh [seed] [override ...]
# Steps/s are in <run>/logs/scalars/train/fps.csv, evaluations in .../eval/reward_mean.csv,
# the curve in <run>/learning_curve.png. Goal: final evaluation >= 3000.
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
shift || true
run_dir="benchmarks/runs/ppo_halfcheetah/seed${seed}"
# a second call continues the run in its folder (total_frames=... raises the budget)
resume=()
[ -f "$run_dir/checkpoint.pt" ] && resume=("resume=$run_dir")
OMP_NUM_THREADS=1 exec taskset -c 1 python train.py algo=ppo env=halfcheetah seed="$seed" \
    logger.progress_bar=false hydra.run.dir="$run_dir" "${resume[@]}" "$@"
