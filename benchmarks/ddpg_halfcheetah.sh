#!/usr/bin/env bash
# DDPG on HalfCheetah-v5 for 1M env steps (CleanRL's settings: conf/algo/ddpg.yaml with
# conf/tuned/ddpg_halfcheetah.yaml), pinned to one core so that it can run in the background
# beside other work:
#     bash benchmarks/ddpg_halfcheetah.sh [seed] [override ...]
# Steps/s are in <run>/logs/scalars/train/fps.csv, evaluations in .../eval/reward_mean.csv,
# the curve in <run>/learning_curve.png. Goal: final evaluation >= 11,000 (CleanRL 10,374 on v4,
# Tianshou 11,719, the TD3 paper's DDPG 8,577). Checkpoints every 100k steps hold the replay
# buffer too (<run>/replay_buffer/, ~170 MB at 1M transitions): a second call resumes the run
# where it stopped, buffer included.
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
shift || true
run_dir="benchmarks/runs/ddpg_halfcheetah/seed${seed}"
# a second call continues the run in its folder (total_frames=... raises the budget)
resume=()
[ -f "$run_dir/checkpoint.pt" ] && resume=("resume=$run_dir")
OMP_NUM_THREADS=1 exec taskset -c 1 python train.py algo=ddpg env=halfcheetah seed="$seed" \
    logger.progress_bar=false hydra.run.dir="$run_dir" "${resume[@]}" "$@"
