#!/usr/bin/env bash
# PPO on Pong from pixels on a GPU machine (the device tool's: one H100 or H200, 16 cores), for at
# most LIMIT seconds (default 480): CleanRL's recipe (conf/tuned/ppo_pong.yaml) with the network on
# the GPU under bf16 autocast (device=cuda, precision=bfloat16) and the envs on the ALE's native
# threads (env.num_threads=0: one per core, at most env.num_envs), evaluated every 100k agent steps
# and stopped at the first evaluation >= +18. SIGINT at the limit ends the batch and saves.
# Prints the machine line, agent steps/s and every evaluation reached.
#     bash benchmarks/gpu_pong.sh [LIMIT] [override ...]     e.g. env.num_envs=16
# DEVICE=cpu runs the same on the CPU (a smoke test of the script).
# Anchors: rl_games reaches 20 in about 2-3 minutes on one GPU, EnvPool's PPO 18 at 4.3M frames.
set -uo pipefail
cd "$(dirname "$0")/.."
limit="${1:-480}"
shift || true
device="${DEVICE:-cuda}"
run_dir="${GPU_PONG_DIR:-benchmarks/runs/gpu_pong}"
rm -rf "$run_dir"
timeout --signal=INT --kill-after=60 "$limit" python train.py algo=ppo env=pong device="$device" precision=bfloat16 \
    threads=0 env.num_threads=0 eval.stop_when_solved=true logger.progress_bar=false hydra.run.dir="$run_dir" "$@"
echo "train.py exit code $? (130: stopped at the limit)"
python - "$run_dir" "$device" <<'PY'
import sys
from pathlib import Path

import numpy as np

from pg_modules.modules.precision import machine_line

run, device = Path(sys.argv[1]), sys.argv[2]
print(machine_line(device))
scalars = run / "logs" / "scalars"
fps = np.loadtxt(scalars / "train" / "fps.csv", delimiter=",", ndmin=2)
print(f"agent steps: {int(fps[-1, 0]):,}, agent steps/s: {fps[-1, 1]:,.0f}")
rewards = np.loadtxt(scalars / "eval" / "reward_mean.csv", delimiter=",", ndmin=2)
walls = np.loadtxt(scalars / "eval" / "wall_time.csv", delimiter=",", ndmin=2)
for (frames, reward), (_, wall) in zip(rewards, walls):
    print(f"eval at {int(frames):,} agent steps ({wall / 60:.1f} min): {reward:+.1f}")
PY
