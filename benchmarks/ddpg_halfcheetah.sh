#!/usr/bin/env bash
# DDPG on HalfCheetah-v5 for 1M env steps (CleanRL's settings: conf/algo/ddpg.yaml with
# conf/tuned/ddpg_halfcheetah.yaml), pinned to one core (DDPG_CORE, default 1) so that it can run
# in the background beside other work:
#     bash benchmarks/ddpg_halfcheetah.sh [seed] [precision: auto | float32 | bfloat16] [override ...]
# Run folder benchmarks/runs/ddpg_halfcheetah/seed<seed>_<precision>. Steps/s are in
# <run>/logs/scalars/train/fps.csv, evaluations in .../eval/reward_mean.csv, the curve in
# <run>/learning_curve.png; `python -m pg_modules.app.report <run> <run> --out DIR` draws a
# precision pair in one picture. Goal: final evaluation >= 11,000 (CleanRL 10,374 on v4, Tianshou
# 11,719, the TD3 paper's DDPG 8,577). Checkpoints every 100k steps hold the replay buffer too
# (<run>/replay_buffer/, ~170 MB at 1M transitions): a second call resumes the run where it
# stopped, buffer included (total_frames=... raises the budget).
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
precision="${2:-auto}"
shift 2 || shift $# || true
run_dir="benchmarks/runs/ddpg_halfcheetah/seed${seed}_${precision}"
resume=()
[ -f "$run_dir/checkpoint.pt" ] && resume=("resume=$run_dir")
core="${DDPG_CORE:-1}"
OMP_NUM_THREADS=1 exec taskset -c "$core" python train.py algo=ddpg env=halfcheetah seed="$seed" precision="$precision" \
    threads=1 logger.progress_bar=false hydra.run.dir="$run_dir" "${resume[@]}" "$@"
