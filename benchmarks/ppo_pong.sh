#!/usr/bin/env bash
# PPO on Pong from pixels, standard Atari setup (conf/tuned/ppo_pong.yaml: native ALE vector env,
# 84x84x4, Nature CNN, CleanRL's ppo_atari hyperparameters; precision=auto: bf16 autocast only
# where the CPU has AMX; on a CPU with AVX-512 bf16 but no AMX it stays float32 unless the
# override precision=bfloat16 is given),
# 10M emulator frames (2.5M agent steps) at most, stopping at the first evaluation >= +18.
# Pinned to one core so that it can run in the background beside other work:
#     bash benchmarks/ppo_pong.sh [seed] [override ...]
# Steps/s are in <run>/logs/scalars/train/fps.csv, evaluations (10 episodes, deterministic, raw
# game score) in .../eval/reward_mean.csv with their wall time in .../eval/wall_time.csv, the
# curve against frames and wall time in <run>/learning_curve.png. Goal: +18 within 10M frames
# and 60 minutes. A second call continues the run in its folder.
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
shift || true
run_dir="benchmarks/runs/ppo_pong/seed${seed}"
resume=()
[ -f "$run_dir/checkpoint.pt" ] && resume=("resume=$run_dir")
core="${PONG_CORE:-1}"
OMP_NUM_THREADS=1 exec taskset -c "$core" python train.py algo=ppo env=pong seed="$seed" \
    logger.progress_bar=false hydra.run.dir="$run_dir" "${resume[@]}" "$@"
