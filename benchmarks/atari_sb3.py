"""A2C and PPO on Pong (standard Atari setup, Nature CNN) against Stable-Baselines3's A2C and PPO, in one run.

Agent steps/s of training, each run in its own child process for ``--frames`` agent steps:

* SB3 ``A2C("CnnPolicy")`` with rl-zoo's Atari settings (16 envs, n_steps 5, frame stack 4,
  ``AtariWrapper``: noop 30, frame skip 4, fire reset, episodic life, 84x84 grayscale, reward
  clipping; RMSprop lr 7e-4, ent 0.01, vf 0.25) on ``ALE/Pong-v5`` (frameskip 1 underneath, the
  wrapper skips; sticky actions 0.25 as v5), against ours ``train.py algo=a2c env=pong``
  (``conf/tuned/a2c_pong.yaml``: the same setup);
* SB3 ``PPO("CnnPolicy")`` with CleanRL's ppo_atari recipe, ours' (``conf/tuned/ppo_atari.yaml``):
  8 envs x 128 steps, 4 epochs of 4 minibatches of 256, clip 0.1 (value clipped by 0.1 too),
  ent 0.01, value coefficient 0.25 on SB3's full MSE (CleanRL's 0.5 x 0.5 MSE), GAE 0.95, Adam
  2.5e-4 with eps 1e-5, grad norm 0.5, no sticky actions; against ours ``train.py algo=ppo env=pong``.

Ours run in ``precision=auto`` unless an override says otherwise (the precision each run used is
printed from its log); SB3 in float32, which is all it has. Prints the machine line, each rate
and each ratio to its SB3 peer (goals: A2C >= 1.6x at 1 thread and >= 2x at 2; PPO >= 1.5x).
SB3 is a benchmark-only extra (``pip install -e .[bench]``). Runs one after the other, never
side by side: ours first, with ``threads=<--threads>`` (``auto``: what a user's run does), then
SB3 with the torch threads ours trained with (read from its log); with ``--repeats N`` the pair
runs N times, which side goes first alternating, and the ratio is the median of the pairs' (a
shared machine's slower spells then fall on both alike).
``train.py`` makes two process settings before torch loads (``pg_modules.app.process_settings``:
the OpenMP spin cap, malloc's thresholds); SB3 runs without them, as it does by itself, unless
``--sb3-process-settings`` gives them to it too.

    python benchmarks/atari_sb3.py [--frames 20000] [--threads 1|2|auto] [--repeats 1] [--algos a2c ppo] [--skip-sb3] [--sb3-process-settings] [override ...]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout: python benchmarks/atari_sb3.py

from benchmarks import QUIET, logged_precision, logged_threads  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402

SB3_CHILD = r"""
import sys
if sys.argv[4] == "1":  # train.py's process settings, before torch loads (--sb3-process-settings)
    sys.path.insert(0, sys.argv[5])
    from pg_modules.app.process_settings import keep_freed_memory, limit_openmp_spin
    limit_openmp_spin()
    keep_freed_memory()
import time, torch
import ale_py, gymnasium as gym
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.env_util import make_atari_env
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecFrameStack
gym.register_envs(ale_py)
algo, frames, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
torch.set_num_threads(threads)
if algo == "a2c":
    env = make_atari_env("ALE/Pong-v5", n_envs=16, seed=0, env_kwargs={"frameskip": 1, "repeat_action_probability": 0.25})
    model = A2C("CnnPolicy", VecFrameStack(env, n_stack=4), ent_coef=0.01, vf_coef=0.25,
                policy_kwargs=dict(optimizer_class=torch.optim.RMSprop, optimizer_kwargs=dict(eps=1e-5, alpha=0.99)),
                seed=0, device="cpu", verbose=0)
else:
    env = make_atari_env("ALE/Pong-v5", n_envs=8, seed=0, env_kwargs={"frameskip": 1, "repeat_action_probability": 0.0})
    model = PPO("CnnPolicy", VecFrameStack(env, n_stack=4), n_steps=128, batch_size=256, n_epochs=4,
                learning_rate=lambda remaining: 2.5e-4 * remaining, clip_range=0.1, clip_range_vf=0.1,
                ent_coef=0.01, vf_coef=0.25, max_grad_norm=0.5, gamma=0.99, gae_lambda=0.95,
                seed=0, device="cpu", verbose=0)
model.set_logger(Logger(None, []))  # verbose=0's logger, without the empty /tmp/SB3-<time> folder
start = time.perf_counter()
model.learn(total_timesteps=frames)
print(frames / (time.perf_counter() - start))
"""
#: SB3's peer of each of our algorithms, and the goal for ours / SB3 at 1 thread and at 2 or more
PEERS = {"a2c": ("A2C, rl-zoo's 16 envs", 1.6, 2.0), "ppo": ("PPO, CleanRL's recipe", 1.5, 1.5)}


def require_sb3() -> None:
    """Exit with one line naming what to install when Stable-Baselines3 (or OpenCV, which its
    AtariWrapper needs) does not import."""
    from pg_modules.utils import missing_package

    hint = missing_package("benchmarks/atari_sb3.py", "stable_baselines3", "cv2", install='pip install -e ".[bench]"')
    if hint is not None:
        sys.exit(f"{hint} (or run with --skip-sb3)")


def sb3_rate(algo: str, frames: int, threads: int, process_settings: bool = False) -> float:
    """SB3's agent steps/s, in a child process; ``process_settings``: with ``train.py``'s
    (:mod:`pg_modules.app.process_settings`), else as SB3 runs by itself."""
    cmd = [sys.executable, "-c", SB3_CHILD, algo, str(frames), str(threads), str(int(process_settings)), str(ROOT)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def our_rate(algo: str, frames: int, threads: str, overrides: list[str]) -> tuple[float, str, int, str]:
    """Agent steps/s of ``train.py algo=<algo> env=pong``, the precision line of its log, and the
    torch threads it trained with and how it chose them."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            str(ROOT / "train.py"),
            f"algo={algo}",
            "env=pong",
            f"total_frames={frames}",
            f"threads={threads}",
            *QUIET,
            f"hydra.run.dir={tmp}/run",
            *overrides,
        ]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        fps = np.loadtxt(Path(tmp) / "run" / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)
        precision = logged_precision(Path(tmp) / "run")
        threads_used, threads_choice = logged_threads(Path(tmp) / "run")
    return float(fps[-1, 1]), precision, threads_used, threads_choice


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=20_000, help="agent steps per run")
    parser.add_argument("--threads", default="1", help="our runs' threads= (1, 2, auto, ...); SB3 gets the count ours used")
    parser.add_argument("--repeats", type=int, default=1, help="ours/SB3 pairs per algorithm, which side first alternating")
    parser.add_argument("--algos", nargs="+", choices=sorted(PEERS), default=sorted(PEERS))
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument(
        "--sb3-process-settings",
        action="store_true",
        help="SB3 runs with train.py's process settings too (OpenMP spin cap, malloc thresholds)",
    )
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for our runs")
    args = parser.parse_intermixed_args()
    if not args.skip_sb3:
        require_sb3()
    start = time.perf_counter()
    for algo in args.algos:
        peer, goal_one, goal_more = PEERS[algo]
        ratios: list[float] = []
        threads = 1  # (set by our first run, which always comes before SB3's)
        for repeat in range(args.repeats):
            sb3 = None
            if repeat % 2 == 1 and not args.skip_sb3:  # SB3 first: the threads of our previous run
                sb3 = sb3_rate(algo, args.frames, threads, args.sb3_process_settings)
            ours, precision, threads, threads_choice = our_rate(algo, args.frames, args.threads, args.overrides)
            # this process takes the same count, so that the machine line shows it
            torch.set_num_threads(threads)
            if repeat == 0:
                print(machine_line(), flush=True)
            if repeat % 2 == 0 and not args.skip_sb3:
                sb3 = sb3_rate(algo, args.frames, threads, args.sb3_process_settings)
            if sb3 is not None:
                settings = ", train.py's process settings" if args.sb3_process_settings else ""
                print(f"SB3 {peer} (float32, {threads} torch thread(s){settings}): {sb3:,.0f} agent steps/s", flush=True)
                ratios.append(ours / sb3)
            goal = goal_one if threads == 1 else goal_more
            ratio = f", {ours / sb3:.2f}x SB3 (goal >= {goal} at {threads} thread(s))" if sb3 else ""
            print(f"ours {algo} Pong ({threads_choice}; {precision}): {ours:,.0f} agent steps/s{ratio}", flush=True)
        if len(ratios) > 1:
            print(f"{algo}: median of {len(ratios)} pairs {statistics.median(ratios):.2f}x SB3", flush=True)
    print(f"({args.frames} agent steps per run, {time.perf_counter() - start:.0f} s in all)")


if __name__ == "__main__":
    main()
