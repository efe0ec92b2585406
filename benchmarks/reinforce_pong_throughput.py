"""REINFORCE Pong throughput: training agent steps/s next to the raw env rate, and peak memory.

In one run: (1) the raw native ALE vector env (same env count, frameskip and sticky
actions as the training env) stepping random actions, no learning; (2) ``train.py
env=pong`` (Karpathy's recipe: 80x80 difference frames, 6400-200-1 net, batches of 10
whole episodes, RMSprop) for ``--frames`` agent steps in a child process; (3) the bare
loop (:func:`bare_loop_rate`: the same recipe without TorchRL or our code, what a training
loop can reach on this machine, in this process with ``train.py``'s process settings:
``pg_modules.app.process_settings``); (4) the raw rate again. Prints the training and bare-loop
rates as ratios of the mean raw rate, and the child's peak resident memory. Goal: ratio
>= 0.6, peak < 3 GB.

    python benchmarks/reinforce_pong_throughput.py [--num-envs 32] [--frames 100000]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# the bare loop runs in this process: with the process settings of train.py's runs (before torch loads)
from pg_modules.app.process_settings import keep_freed_memory, limit_openmp_spin, process_note  # noqa: E402

limit_openmp_spin()
keep_freed_memory()

import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks import QUIET, logged_precision, logged_threads  # noqa: E402
from benchmarks.ale_reference import make_ale_vector_env  # noqa: E402
from benchmarks.pong_raw_rate import raw_ale_rate  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402


def training_rate(num_envs: int, frames: int, out: Path, overrides: list[str]) -> tuple[float, float, float, str]:
    """(agent steps/s of the training loop, wall seconds, peak RSS in GB, the precision its log names) of one train.py run."""
    cmd = [
        sys.executable,
        str(ROOT / "train.py"),
        "env=pong",
        f"env.num_envs={num_envs}",
        f"total_frames={frames}",
        *QUIET,
        f"hydra.run.dir={out}",
        *overrides,
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    fps = np.loadtxt(out / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)
    peak_gb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024**2  # KB on Linux
    return float(fps[-1, 1]), wall, peak_gb, logged_precision(out)


def bare_loop_rate(
    num_envs: int,
    seconds: float,
    threads: int,
    bfloat16: bool,
    *,
    episodes_per_batch: int = 10,
    max_episode_frames: int = 108_000,
    seed: int = 0,
    min_updates: int = 1,
) -> tuple[float, int]:
    """Agent steps/s of a bare loop of REINFORCE Pong: the recipe without TorchRL or our code.

    The same native ALE vector env as the raw rate (its automatic threads), and per step only what
    any implementation of Karpathy's recipe does: the crop, downsample and background lookup
    (numpy), the difference frame (zeros at an episode start), the 6400-200-1 policy's forward and
    a Bernoulli draw (torch, one thread, as ``collector.threads=auto`` collects Pong); every
    ``episodes_per_batch`` finished episodes, the update (``threads`` torch threads): returns
    restarted at each point and standardised, one forward and backward over the batch, an RMSprop
    step. No logging, no checks, no whole-episode batches (the unfinished rest of each env's game
    stays in the next batch). The network runs under bfloat16 autocast with ``bfloat16`` (both
    forwards, as the training run's ``precision`` does when it picks it). Times ``seconds`` after
    a warm-up of 50 vector steps, and on until ``min_updates`` updates are in the timed stretch
    (a slow machine's figure then still includes the update's cost).

    Returns:
        (agent steps/s, updates made while timed).
    """
    venv = make_ale_vector_env(
        num_envs=num_envs, frameskip=4, repeat_action_probability=0.25, max_episode_frames=max_episode_frames
    )
    lut = np.ones(256, dtype=np.int8)
    lut[[0, 144, 109]] = 0
    mlp = torch.nn.Sequential(torch.nn.Linear(6400, 200), torch.nn.ReLU(), torch.nn.Linear(200, 1))

    def net(x: torch.Tensor) -> torch.Tensor:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bfloat16):
            return mlp(x).float()

    optim = torch.optim.RMSprop(mlp.parameters(), lr=1e-4, alpha=0.99, eps=1e-5)
    ale_actions = np.array([3, 2])  # index 0 = DOWN, 1 = UP

    def update(frames: list, actions: list, rewards: list) -> None:
        torch.set_num_threads(threads)
        x = torch.stack(frames)  # [T, N, 6400] int8
        r = torch.from_numpy(np.stack(rewards))  # [T, N]
        g = torch.zeros_like(r)
        running = torch.zeros(num_envs)
        for t in range(len(rewards) - 1, -1, -1):
            running = torch.where(r[t] != 0, r[t], 0.99 * running)
            g[t] = running
        g = (g - g.mean()) / (g.std() + 1e-8)
        logits = net(x.flatten(0, 1).float()).squeeze(-1)
        a = torch.stack(actions).flatten().float()
        loss = -(torch.nn.functional.logsigmoid(torch.where(a > 0, logits, -logits)) * g.flatten()).mean()
        optim.zero_grad()
        loss.backward()
        optim.step()
        torch.set_num_threads(1)

    try:
        torch.set_num_threads(1)
        obs, _ = venv.reset(seed=seed)
        prev = torch.from_numpy(lut.take(obs[:, 0, 35:195:2, ::2, 0])).flatten(1)
        x = torch.zeros_like(prev)
        frames, actions, rewards, episodes = [], [], [], 0
        steps, updates, start = 0, 0, None
        while True:
            with torch.no_grad():
                p_up = torch.sigmoid(net(x.float())).squeeze(-1)
            action = (torch.rand(num_envs) < p_up).long()
            frames.append(x)
            actions.append(action)
            obs, reward, terminated, truncated, _ = venv.step(ale_actions[action.numpy()])
            rewards.append(reward.astype(np.float32))
            cur = torch.from_numpy(lut.take(obs[:, 0, 35:195:2, ::2, 0])).flatten(1)
            done = torch.from_numpy(terminated | truncated)
            x = torch.where(done.unsqueeze(-1), 0, cur - prev)
            prev = cur
            episodes += int(done.sum())
            if episodes >= episodes_per_batch:
                update(frames, actions, rewards)
                frames, actions, rewards, episodes = [], [], [], 0
                updates += start is not None
            steps += 1
            if start is None and steps == 50:  # the warm-up's end
                start, steps, updates = time.perf_counter(), 0, 0
            elif start is not None and updates >= min_updates and time.perf_counter() - start >= seconds:
                return steps * num_envs / (time.perf_counter() - start), updates
    finally:
        venv.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=32, help="env=pong's count by default")
    parser.add_argument("--frames", type=int, default=100_000, help="agent steps of training to time")
    parser.add_argument("--raw-seconds", type=float, default=20.0)
    parser.add_argument("--bare-seconds", type=float, default=30.0, help="the bare loop's timed seconds (0: leave it out)")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for the training run, e.g. threads=2")
    args = parser.parse_args()

    raw_before = raw_ale_rate(args.num_envs, 4, 0.25, args.raw_seconds)
    with tempfile.TemporaryDirectory() as tmp:
        train, wall, peak_gb, precision = training_rate(args.num_envs, args.frames, Path(tmp) / "run", args.overrides)
        threads, threads_choice = logged_threads(Path(tmp) / "run")
    bf16 = "bfloat16" in precision.split(" (", 1)[0]
    bare, bare_updates = bare_loop_rate(args.num_envs, args.bare_seconds, threads, bf16) if args.bare_seconds > 0 else (None, 0)
    raw_after = raw_ale_rate(args.num_envs, 4, 0.25, args.raw_seconds)
    raw = (raw_before + raw_after) / 2
    torch.set_num_threads(threads)  # the training run's count, for the machine line
    print(machine_line())
    print(
        f"raw ALE vector env, {args.num_envs} envs, random actions: {raw_before:.0f} / {raw_after:.0f} agent steps/s (before / after)"
    )
    print(
        f"REINFORCE training, {args.num_envs} envs, {threads_choice}, {precision}: {train:.0f} agent steps/s "
        f"({args.frames} steps, {wall:.0f} s with start-up)"
    )
    if bare is not None:
        print(
            f"bare loop (no TorchRL, {'bfloat16 autocast' if bf16 else 'float32'}, update at {threads} threads, {process_note()}): "
            f"{bare:.0f} agent steps/s ({bare_updates} updates in {args.bare_seconds:.0f} s)"
        )
    print(f"ratio training / raw: {train / raw:.2f} (goal >= 0.60)")
    if bare is not None:
        print(f"ratio bare loop / raw: {bare / raw:.2f} (a training loop's limit here); training / bare loop: {train / bare:.2f}")
    print(f"peak memory of the training process: {peak_gb:.2f} GB (goal < 3 GB)")
    print(f"training overrides: {' '.join(args.overrides) or 'none'}")


if __name__ == "__main__":
    main()
