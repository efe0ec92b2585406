"""DDPG training steps/s on HalfCheetah-v5 against its limit and against Stable-Baselines3, in one run.

One update per env step, batch 256, ReLU 256-256 actor and critic, Adam 3e-4, tau 0.005, one env,
Gaussian noise 0.1, one torch thread, the networks in ``--precision`` (``auto``: what
``precision=auto`` picks for this network on this machine, float32 or bfloat16 autocast; the
bare loop computes in the same). Three loops, each timed over ``--steps`` env steps of its
learning phase (after ``--warmup`` uniform random steps that fill the buffer):

* ``ours``: ``python train.py algo=ddpg env=halfcheetah``'s trainer
  (:class:`~pg_modules.app.trainers.OffPolicyTrainer`: TorchRL Collector, ReplayBuffer,
  DPGLoss, SoftUpdate; evaluation and checkpoints off), steps/s from its ``train/wall_time`` rows;
* ``bare``: the limit, plain PyTorch and gymnasium: the update of ``../shared/bench/ddpg_update_limit.py``
  (CleanRL's order: critic step, actor step, Polyak) on a preallocated tensor buffer, plus the raw
  env step and the actor's forward for the action (``--bare-adam``: PyTorch's default Adam, the
  limit's, or ``fused``), its forwards under ``torch.autocast`` when the precision is bfloat16;
* ``sb3``: Stable-Baselines3's ``DDPG`` with the same settings (``pip install -e ".[bench]"``), in
  float32 (it has no mixed precision).

The loops run in ``--rounds`` alternating rounds (the machine's load varies) and the best round of
each counts, in steps per wall second and per second of the process's own CPU time (which other
load on a shared core does not inflate). Printed: the machine line, the precision, both rates for
each, ``ours / bare`` (goal >= 0.95) and ``ours / sb3`` (goal >= 1.2).

    OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/ddpg_speed.py --steps 3000 --rounds 3 [--precision auto] [--also-steps-per-env 8]

``--also-steps-per-env 8`` adds our trainer collecting 8 steps per batch and then taking their 8
updates (still one update per env step; the collector's and the buffer's per-call costs spread
over 8 frames).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pg_modules.modules.precision import machine_line  # noqa: E402

ENV_ID, BATCH, LR, TAU, GAMMA, NOISE, HIDDEN = "HalfCheetah-v5", 256, 3e-4, 0.005, 0.99, 0.1, 256


def _clock():
    return time.perf_counter(), time.process_time()


def _rates(start, end, steps) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second of this process)."""
    return steps / (end[0] - start[0]), steps / (end[1] - start[1])


def ours(steps: int, warmup: int, seed: int, overrides=()) -> tuple[float, float]:
    from pg_modules.app.trainers import OffPolicyTrainer
    from tests.helpers import compose_cfg

    cfg = compose_cfg(
        "algo=ddpg",
        "env=halfcheetah",
        f"seed={seed}",
        f"total_frames={warmup + steps}",
        f"algo.init_random_frames={warmup}",
        f"algo.learning_starts={warmup}",
        "algo.save_buffer=false",
        "eval.interval_frames=0",
        "eval.episodes=1",
        "eval.max_steps=1",
        "checkpoint.interval_frames=0",
        "logger.progress_bar=false",
        "threads=1",
        *overrides,
    )
    mark = warmup + min(1000, steps // 4)  # past the first updates (oneDNN warm-up)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = OffPolicyTrainer(cfg, run_dir)
        update, clock = trainer._update, {}

        def timed_update(batch, frames_before_batch):  # the whole loop between two batches is timed
            if trainer.frames >= mark and "start" not in clock:
                clock["start"], clock["frames"] = _clock(), trainer.frames
            out = update(batch, frames_before_batch)
            clock["end"], clock["last"] = _clock(), trainer.frames
            return out

        trainer._update = timed_update
        trainer.train()
    return _rates(clock["start"], clock["end"], clock["last"] - clock["frames"])


def bare(steps: int, warmup: int, seed: int, adam: str, dtype: torch.dtype) -> float:
    torch.manual_seed(seed)
    low_precision = dtype != torch.float32
    env = gym.make(ENV_ID)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    low, high = torch.as_tensor(env.action_space.low), torch.as_tensor(env.action_space.high)
    scale, loc = (high - low) / 2, (high + low) / 2

    def mlp(i, o):
        return nn.Sequential(nn.Linear(i, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, o))

    actor, critic = mlp(obs_dim, act_dim), mlp(obs_dim + act_dim, 1)
    target_actor, target_critic = copy.deepcopy(actor), copy.deepcopy(critic)
    kwargs = {"fused": True} if adam == "fused" else {}
    actor_optim, critic_optim = (
        torch.optim.Adam(actor.parameters(), LR, **kwargs),
        torch.optim.Adam(critic.parameters(), LR, **kwargs),
    )
    size = warmup + steps
    buf = {k: torch.zeros(size, d) for k, d in (("s", obs_dim), ("a", act_dim), ("r", 1), ("s2", obs_dim), ("d", 1))}
    pairs = list(
        zip([*actor.parameters(), *critic.parameters()], [*target_actor.parameters(), *target_critic.parameters()], strict=True)
    )

    def net_forward(net, x):  # the network in the run's precision, its output in float32
        with torch.autocast("cpu", dtype=dtype, enabled=low_precision):
            return net(x).float()

    def mu(net, s):
        return loc + scale * torch.tanh(net_forward(net, s))

    def update(n):
        idx = torch.randint(0, n, (BATCH,))
        s, a, r, s2, d = (buf[k][idx] for k in ("s", "a", "r", "s2", "d"))
        with torch.no_grad():
            y = r + GAMMA * (1 - d) * net_forward(target_critic, torch.cat([s2, mu(target_actor, s2)], -1))
        critic_loss = ((net_forward(critic, torch.cat([s, a], -1)) - y) ** 2).mean()
        critic_optim.zero_grad()
        critic_loss.backward()
        critic_optim.step()
        actor_loss = -net_forward(critic, torch.cat([s, mu(actor, s)], -1)).mean()
        actor_optim.zero_grad()
        actor_loss.backward()
        actor_optim.step()
        with torch.no_grad():
            for p, tp in pairs:
                tp.lerp_(p, TAU)

    obs, _ = env.reset(seed=seed)
    mark = warmup + min(1000, steps // 4)
    for t in range(size):
        if t == mark:
            start = _clock()
        if t < warmup:
            action = env.action_space.sample()
        else:
            with torch.no_grad():
                a = mu(actor, torch.as_tensor(obs, dtype=torch.float32))
                a = (a + NOISE * scale * torch.randn(act_dim)).clamp(low, high)
            action = a.numpy()
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for k, v in (("s", obs), ("a", action), ("r", reward), ("s2", next_obs), ("d", float(terminated))):
            buf[k][t] = torch.as_tensor(v, dtype=torch.float32)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
        if t >= warmup:
            update(t + 1)
    return _rates(start, _clock(), size - mark)


def run_precision(name: str):
    """precision=name resolved as our run resolves it (:func:`~pg_modules.app.builders.precision.precision_choice`)."""
    from pg_modules.app.builders.envs import make_env
    from pg_modules.app.builders.precision import precision_choice
    from tests.helpers import compose_cfg

    cfg = compose_cfg("algo=ddpg", "env=halfcheetah", f"precision={name}", "threads=1")
    env = make_env(cfg.env, seed=0)
    try:
        return precision_choice(cfg, env, torch.device("cpu"))
    finally:
        env.close()


def require_sb3() -> None:
    """Exit with one line naming what to install when Stable-Baselines3 does not import."""
    from pg_modules.utils import missing_package

    hint = missing_package("benchmarks/ddpg_speed.py", "stable_baselines3", install='pip install -e ".[bench]"')
    if hint is not None:
        sys.exit(f"{hint} (or run with --skip-sb3)")


def sb3(steps: int, warmup: int, seed: int) -> float:
    from stable_baselines3 import DDPG
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make(ENV_ID)
    act_dim = env.action_space.shape[0]
    mark = warmup + min(1000, steps // 4)

    class Clock(BaseCallback):
        start = None

        def _on_step(self) -> bool:
            if self.num_timesteps == mark:
                Clock.start = _clock()
            return True

    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=LR,
        buffer_size=warmup + steps,
        learning_starts=warmup,
        batch_size=BATCH,
        tau=TAU,
        gamma=GAMMA,
        train_freq=1,
        gradient_steps=1,
        seed=seed,
        device="cpu",
        action_noise=NormalActionNoise(np.zeros(act_dim), NOISE * np.ones(act_dim)),
        policy_kwargs={"net_arch": [HIDDEN, HIDDEN]},
    )
    model.set_logger(Logger(None, []))  # its default logger's outputs (none), without the empty /tmp/SB3-<time> folder
    model.learn(total_timesteps=warmup + steps, callback=Clock())
    return _rates(Clock.start, _clock(), warmup + steps - mark)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="env steps (= updates) timed per loop and round")
    parser.add_argument("--warmup", type=int, default=1000, help="uniform random steps before learning")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--bare-adam", choices=["default", "fused"], default="default")
    parser.add_argument(
        "--precision",
        choices=["auto", "float32", "bfloat16"],
        default="auto",
        help="the networks' precision in ours and the bare loop (auto: precision=auto's choice on this machine)",
    )
    parser.add_argument("--skip-sb3", action="store_true")
    parser.add_argument("--skip-bare", action="store_true")
    parser.add_argument(
        "--also-steps-per-env",
        type=int,
        default=None,
        metavar="K",
        help="also time ours collecting K steps per batch (then K updates): collector.steps_per_env=K",
    )
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of our run, e.g. collector.steps_per_env=8")
    args = parser.parse_intermixed_args()
    if not args.skip_sb3:
        require_sb3()
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    choice = run_precision(args.precision)
    dtype = choice.dtype
    precision = f"precision={str(dtype).removeprefix('torch.')}"
    overrides = [precision, *args.overrides]
    loops = {"ours": lambda: ours(args.steps, args.warmup, 0, overrides)}
    if args.also_steps_per_env:
        k = args.also_steps_per_env
        loops[f"ours_k{k}"] = lambda: ours(args.steps, args.warmup, 0, [*overrides, f"collector.steps_per_env={k}"])
    if not args.skip_bare:
        loops["bare"] = lambda: bare(args.steps, args.warmup, 0, args.bare_adam, dtype)
    if not args.skip_sb3:
        loops["sb3"] = lambda: sb3(args.steps, args.warmup, 0)
    rates: dict[str, list[tuple[float, float]]] = {name: [] for name in loops}
    for r in range(args.rounds):
        for name, loop in loops.items():
            rates[name].append(loop())
            wall, cpu = rates[name][-1]
            print(f"round {r}: {name} {wall:.1f} steps/s wall, {cpu:.1f} per CPU second", flush=True)
    print(f"\n{machine_line()}")
    print(f"precision: ours and bare {str(dtype).removeprefix('torch.')} ({choice.note}); sb3 float32")
    print(f"DDPG {ENV_ID}, 1 update/step, batch {BATCH}, {HIDDEN}-{HIDDEN}, Adam; best of {args.rounds} rounds")
    print("(wall: steps per second; CPU: steps per second of the process's own CPU time, the figure that")
    print(" other load on the core does not move)")
    best = {}
    for name, values in rates.items():
        best[name] = (max(v[0] for v in values), max(v[1] for v in values))
        print(
            f"  {name:7s} wall {best[name][0]:7.1f}   CPU {best[name][1]:7.1f}   (rounds: {', '.join(f'{w:.0f}/{c:.0f}' for w, c in values)})"
        )
    for mine in [name for name in best if name.startswith("ours")]:
        for other, goal in (("bare", 0.95), ("sb3", 1.2)):
            if other in best:
                print(
                    f"  {mine} / {other:4s} = {best[mine][0] / best[other][0]:.2f} wall, "
                    f"{best[mine][1] / best[other][1]:.2f} CPU   (goal >= {goal})"
                )


if __name__ == "__main__":
    main()
