#!/usr/bin/env bash
# REINFORCE on Pong with Karpathy's recipe, ours against the 2016 script, side by side for N minutes:
#   * ours: train.py algo=reinforce env=pong (conf/env/pong.yaml + conf/tuned/reinforce_pong.yaml),
#     pinned to core OURS_CORE (default 0), stopped by `timeout` after N minutes of training
#     (+ STARTUP_S, default 30 s, for imports and env creation, which its wall-time log leaves out);
#   * the 2016 numpy pg-pong.py (benchmarks/karpathy_pg_pong.py), pinned to core NUMPY_CORE
#     (default 1), stopping itself after N minutes (at the end of an episode);
# then benchmarks/reinforce_pong_vs_2016.py draws the running reward of both against wall time
# and agent steps into PNG (default docs/reinforce_pong_vs_2016.png) and prints a table.
#
#     bash benchmarks/reinforce_pong_vs_2016.sh [minutes=25] [train.py override ...]
#
# Environment: OURS_CORE, NUMPY_CORE, SEED (0), STARTUP_S (30), RUN_ROOT (the folder of both runs,
# default benchmarks/runs/reinforce_pong_2016cmp; it must not exist yet: TorchRL's CSV logger
# appends to old logs), PNG, NOTE (the figure's hardware line; default: CPU model and cores).
# A killed train.py keeps its logs: TorchRL's CSVLogger writes and flushes each row as it logs
# it. It leaves no learning_curve.png and no final checkpoint (SIGTERM ends it at once).
# Smoke test, both on core 0, 1 minute:
#     OURS_CORE=0 NUMPY_CORE=0 RUN_ROOT=/tmp/cmp PNG=/tmp/cmp/cmp.png bash benchmarks/reinforce_pong_vs_2016.sh 1 env.num_envs=4
set -euo pipefail
cd "$(dirname "$0")/.."
minutes="${1:-25}"
shift || true  # the rest: extra Hydra overrides of our run (e.g. env.num_envs=4 for a quick smoke test)
ours_core="${OURS_CORE:-0}"
numpy_core="${NUMPY_CORE:-1}"
seed="${SEED:-0}"
startup_s="${STARTUP_S:-30}"
run_root="${RUN_ROOT:-benchmarks/runs/reinforce_pong_2016cmp}"
png="${PNG:-docs/reinforce_pong_vs_2016.png}"
if [ -e "$run_root" ]; then
    echo "$run_root exists: remove it (or set RUN_ROOT) for a fresh comparison" >&2
    exit 2
fi
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//' || true)"
if [ "$ours_core" = "$numpy_core" ]; then
    default_note="${cpu:-CPU}: both runs on core $ours_core of $(nproc) (sharing it)"
else
    default_note="${cpu:-CPU}: each run pinned to one core of $(nproc), side by side"
fi
note="${NOTE:-$default_note}"
mkdir -p "$run_root/karpathy_2016"

pids=()
cleanup() { for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done; }
trap cleanup INT TERM

echo "$(date -Is) starting both runs for $minutes min: ours on core $ours_core, 2016 numpy on core $numpy_core; logs in $run_root"
OMP_NUM_THREADS=1 timeout --signal=TERM --kill-after=30 "$(( minutes * 60 + startup_s ))" \
    taskset -c "$ours_core" python train.py algo=reinforce env=pong seed="$seed" logger.progress_bar=false \
    hydra.run.dir="$run_root/ours" eval.interval_frames=0 checkpoint.interval_frames=500000 \
    total_frames=1000000000 "$@" >"$run_root/ours.out" 2>&1 &
pids+=($!)
OMP_NUM_THREADS=1 taskset -c "$numpy_core" python benchmarks/karpathy_pg_pong.py --minutes "$minutes" --seed "$seed" \
    --quiet --out "$run_root/karpathy_2016/log.csv" >"$run_root/karpathy_2016.out" 2>&1 &
pids+=($!)

status=0
wait "${pids[0]}" || { rc=$?; [ "$rc" -eq 124 ] || { echo "train.py exited with $rc (see $run_root/ours.out)" >&2; status=1; }; }
wait "${pids[1]}" || { echo "karpathy_pg_pong.py failed (see $run_root/karpathy_2016.out)" >&2; status=1; }
trap - INT TERM
echo "$(date -Is) both runs ended"

# one torch thread, as both runs had: the machine line it prints names the threads the runs ran with
OMP_NUM_THREADS=1 python benchmarks/reinforce_pong_vs_2016.py --ours "$run_root/ours" --numpy "$run_root/karpathy_2016/log.csv" \
    --png "$png" --note "$note"
exit "$status"
