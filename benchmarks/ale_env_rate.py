"""ALE env throughput: the raw native vector env vs. our lean TorchRL env vs. the GymWrapper path.

Random actions, agent steps per second (one agent step = one sub-env step = ``frameskip``
emulator frames), in one run with the same env count and settings for every case:

(a) ``native``: the raw :class:`ale_py.vector_env.AtariVectorEnv` (``venv.step`` of pre-drawn
    numpy actions, no TorchRL);
(b) ``AleVectorEnv``: :class:`pg_modules.envs.ale.AleVectorEnv` over the same native env,
    ``step_and_maybe_reset`` with ``episode_reward`` / ``step_count`` computed by the env;
(c) ``GymWrapper``: the previous path, TorchRL's :class:`~torchrl.envs.GymWrapper` over the same
    native env + ``VecGymEnvTransform`` + :class:`~torchrl.envs.RewardSum` +
    :class:`~torchrl.envs.StepCounter` (same entries as (b));

and, in the raw Karpathy mode, the whole :func:`pg_modules.envs.pong.make_pong_env` (Karpathy
preprocessing, frame difference, action subset) over (b) and over (c). Settings:

* ``raw``: Karpathy's Pong, 32 envs, raw RGB frames ``[N, 1, 210, 160, 3]`` (ALE v5 frames: no
  resize, max-pool, no-op or FIRE reset);
* ``standard``: the standard Atari setup of ``env=atari`` (84x84 grayscale, 4-frame stack,
  max-pool, no-op starts, FIRE reset, episodic life), 8 and 16 envs.

Both with frameskip 4 and sticky actions 0.25. Every figure is the median of ``--repeats``
interleaved runs (so that the load of a shared machine hits every case alike), on the wall
clock and on this process's CPU time, with its ratio against (a). The native env runs
``num_threads=0`` threads (one per usable core, at most ``num_envs``): pin the process
(``taskset -c 0``) for single-core figures.

TorchRL's own :class:`~torchrl.envs.MultiThreadedEnv` (over EnvPool) is measured beside them
when ``envpool`` can be imported (it is no dependency of ours; the script says so and skips it
otherwise). TorchRL 0.15's EnvPool wrapper needs envpool 0.8 (gym spaces), ``gym`` and
``treevalue``: measure it from a side environment,

    python -m venv --system-site-packages /tmp/ep && /tmp/ep/bin/pip install envpool==0.8.4 gym==0.26.2 treevalue
    OMP_NUM_THREADS=1 taskset -c 0 /tmp/ep/bin/python benchmarks/ale_env_rate.py --raw-envs --standard-envs 8 16

(2026-12-15, one core, the other busy, 8 envs: AleVectorEnv 0.91 of the native env's rate,
EnvPool's MultiThreadedEnv 0.83, GymWrapper 0.75: AleVectorEnv stays.)

    OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/ale_env_rate.py
    python benchmarks/ale_env_rate.py --seconds 1 --repeats 3 --game Breakout

Example:
    >>> rates = measure(make_cases("standard", 2, "Pong"), seconds=0.1, repeats=1)
    >>> sorted(rates) == ["AleVectorEnv", "GymWrapper", "native"] and all(r[0] > 0 for r in rates.values())
    True
"""

from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

# run from a checkout: python benchmarks/ale_env_rate.py (first on the path: TorchRL's wheel installs a
# top-level ``benchmarks`` namespace package of its own)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.ale_reference import ale_gym_wrapper_env, make_pong_env  # noqa: E402
from pg_modules.envs.ale import RAW_FRAMES, AleVectorEnv, make_native_vector_env  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402

#: ``env=atari`` (conf/env/atari.yaml) settings, training env
STANDARD = {"episodic_life": True}
COMMON = {"frameskip": 4, "repeat_action_probability": 0.25}
_NATIVE_ONLY = ("episodic_life",)  # ours, not the native env's


class _Native:
    """(a): the raw native vector env stepping pre-drawn numpy actions."""

    def __init__(self, venv, actions: np.ndarray):
        self.venv, self.actions, self.t = venv, actions, 0
        self.num_envs = venv.num_envs
        venv.reset(seed=0)

    def step(self):
        self.venv.step(self.actions[self.t % len(self.actions)])
        self.t += 1

    def close(self):
        self.venv.close()


class _TorchRL:
    """(b), (c): ``step_and_maybe_reset`` of a TorchRL env with pre-drawn actions."""

    def __init__(self, env, actions: torch.Tensor):
        self.env, self.actions, self.t = env, actions, 0
        self.num_envs = env.batch_size[0]
        env.set_seed(0)
        self.td = env.reset()

    def step(self):
        self.td["action"] = self.actions[self.t % len(self.actions)]
        _, self.td = self.env.step_and_maybe_reset(self.td)
        self.t += 1

    def close(self):
        self.env.close()


def make_cases(mode: str, num_envs: int, game: str = "Pong") -> dict:
    """``{name: factory}``; each factory returns a stepper with ``step()`` and ``close()``."""
    settings = {**COMMON, **(RAW_FRAMES if mode == "raw" else STANDARD)}
    native_settings = {k: v for k, v in settings.items() if k not in _NATIVE_ONLY}
    probe = make_native_vector_env(game, 1, **native_settings)
    n_actions = int(probe.single_action_space.n)
    probe.close()
    rng = np.random.default_rng(0)
    if mode == "raw":  # Karpathy's two actions, UP (2) and DOWN (3), on the base envs
        np_actions = np.array([2, 3])[rng.integers(0, 2, size=(4096, num_envs))]
    else:
        np_actions = rng.integers(0, n_actions, size=(4096, num_envs))
    t_actions = torch.from_numpy(np_actions)
    cases = {
        "native": lambda: _Native(make_native_vector_env(game, num_envs, **native_settings), np_actions),
        "AleVectorEnv": lambda: _TorchRL(AleVectorEnv(game, num_envs, **settings), t_actions),
        "GymWrapper": lambda: _TorchRL(ale_gym_wrapper_env(make_native_vector_env(game, num_envs, **native_settings)), t_actions),
    }
    if mode == "raw":
        subset = torch.from_numpy(rng.integers(0, 2, size=(4096, num_envs)))
        for name, backend in (
            ("make_pong_env/AleVectorEnv", "ale_vector"),
            ("make_pong_env/GymWrapper", "ale_vector_gym_wrapper"),
        ):
            cases[name] = lambda backend=backend: _TorchRL(
                make_pong_env(num_envs=num_envs, backend=backend, env_id=f"ALE/{game}-v5", **COMMON), subset
            )
    cases.update(_envpool_cases(mode, num_envs, game))
    return cases


def envpool_status() -> str | None:
    """``None`` if EnvPool can be imported, else why TorchRL's MultiThreadedEnv is not measured."""
    try:
        import envpool  # noqa: F401
    except ImportError as error:
        return (
            f"envpool cannot be imported ({error}): TorchRL's MultiThreadedEnv (EnvPool) not measured; "
            "it is not installed in this environment and there is no network to install it"
        )
    return None


def _envpool_cases(mode: str, num_envs: int, game: str) -> dict:
    """TorchRL's MultiThreadedEnv over EnvPool, standard mode only (EnvPool has no raw-RGB
    full-screen preset that matches ours), when envpool is installed."""
    if mode != "standard" or envpool_status() is not None:
        return {}
    from torchrl.envs import MultiThreadedEnv

    def make():
        env = MultiThreadedEnv(
            num_envs,
            f"{game}-v5",
            create_env_kwargs={"episodic_life": True, "reward_clip": False, "repeat_action_probability": 0.25},
        )
        n = int(env.action_spec.space.n)
        return _TorchRL(env, torch.randint(0, n, (4096, num_envs), generator=torch.Generator().manual_seed(0)))

    return {"MultiThreadedEnv (EnvPool)": make}


def measure(cases: dict, *, seconds: float = 2.0, repeats: int = 3, warmup_steps: int = 20) -> dict:
    """``{name: (median steps/s wall, median steps/s CPU)}``: each case built once, then ``repeats``
    interleaved timed runs of ``seconds`` each."""
    steppers = {name: make() for name, make in cases.items()}
    try:
        for stepper in steppers.values():
            for _ in range(warmup_steps):
                stepper.step()
        wall, cpu = {name: [] for name in cases}, {name: [] for name in cases}
        for _ in range(repeats):
            for name, stepper in steppers.items():
                steps, t0, c0 = 0, time.perf_counter(), time.process_time()
                deadline = t0 + seconds
                while True:
                    stepper.step()
                    steps += 1
                    now = time.perf_counter()
                    if now >= deadline:
                        break
                c1 = time.process_time()
                wall[name].append(steps * stepper.num_envs / (now - t0))
                cpu[name].append(steps * stepper.num_envs / max(c1 - c0, 1e-9))
    finally:
        for stepper in steppers.values():
            stepper.close()
    return {name: (statistics.median(wall[name]), statistics.median(cpu[name])) for name in cases}


def report(title: str, rates: dict) -> str:
    base_wall, base_cpu = rates["native"]
    lines = [title, f"  {'case':<28} {'steps/s':>9} {'x native':>9} {'CPU steps/s':>12} {'x native':>9}"]
    for name, (w, c) in rates.items():
        lines.append(f"  {name:<28} {w:>9.0f} {w / base_wall:>9.2f} {c:>12.0f} {c / base_cpu:>9.2f}")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="seconds per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved timed runs per case (median)")
    parser.add_argument("--game", default="Pong", help="game of the standard mode (raw mode: Pong)")
    parser.add_argument("--raw-envs", type=int, nargs="*", default=[32])
    parser.add_argument("--standard-envs", type=int, nargs="*", default=[8, 16])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    print(machine_line())
    print("random actions, frameskip 4, sticky actions 0.25")
    status = envpool_status()
    if status:
        print(status)
    for n in args.raw_envs:
        print(
            report(
                f"\nraw Karpathy mode (Pong, RGB 210x160, stack 1), {n} envs",
                measure(make_cases("raw", n), seconds=args.seconds, repeats=args.repeats),
            )
        )
    for n in args.standard_envs:
        title = f"\nstandard mode ({args.game}, 84x84 gray, stack 4, max-pool, no-op/FIRE reset, episodic life), {n} envs"
        print(report(title, measure(make_cases("standard", n, args.game), seconds=args.seconds, repeats=args.repeats)))


if __name__ == "__main__":
    main()
