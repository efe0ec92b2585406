#!/usr/bin/env bash
# PPO on Pong from pixels with CleanRL's ppo_atari recipe (conf/tuned/ppo_pong.yaml, via
# tuned/ppo_atari.yaml: native ALE vector env without sticky actions as *NoFrameskip-v4, 84x84x4,
# Nature CNN, CleanRL's hyperparameters and lr schedule), 2.5M agent steps (10M emulator frames),
# evaluated every 100k agent steps (10 episodes, deterministic, raw game score) and run to the end
# (eval.stop_when_solved=false) so that a collapse after reaching +18 shows.
# Pinned to one core (PONG_CORE, default 1) so that it can run in the background beside other work:
#     bash benchmarks/ppo_pong.sh [seed] [precision: float32 | bfloat16 | auto] [override ...]
# Run folder benchmarks/runs/ppo_pong/seed<seed>_<precision>; a second call with the same seed and
# precision continues the run from its last checkpoint (every 100k agent steps). Steps/s are in
# <run>/logs/scalars/train/fps.csv, evaluations in .../eval/reward_mean.csv with their wall time in
# .../eval/wall_time.csv, the curve against frames and wall time in <run>/learning_curve.png.
# Goal: a 10-episode evaluation >= +18 within 2.5M agent steps, every later one >= +15.
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
precision="${2:-float32}"
shift 2 || shift $# || true
run_dir="benchmarks/runs/ppo_pong/seed${seed}_${precision}"
resume=()
[ -f "$run_dir/checkpoint.pt" ] && resume=("resume=$run_dir")
core="${PONG_CORE:-1}"
OMP_NUM_THREADS=1 exec taskset -c "$core" python train.py algo=ppo env=pong seed="$seed" precision="$precision" \
    threads=1 eval.stop_when_solved=false logger.progress_bar=false hydra.run.dir="$run_dir" "${resume[@]}" "$@"
