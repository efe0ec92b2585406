"""Env and collection throughput on CartPole-v1: raw gymnasium vector envs, TorchRL's GymWrapper
path (``env.backend=gym_wrapper``), our lean :class:`~pg_modules.envs.GymVectorEnv` (``env.backend=gym``),
and each inside TorchRL's :class:`~torchrl.collectors.Collector` with a small softmax MLP policy.

    python benchmarks/env_step_rate.py                 # 8 envs, frames_per_batch 40, 5 interleaved repeats
    python benchmarks/env_step_rate.py --repeats 9 --seconds 2

Every figure is "env steps per second" (agent steps, all sub-envs together), the median of
``--repeats`` runs interleaved with the others (so that the load of a shared machine hits every
case alike), measured both on the wall clock and on this process's CPU time (steadier when
other processes compete for the cores). Ratios are against the GymWrapper path of the same kind.

Random-action cases step pre-drawn actions (no policy). The two physics cases time
:class:`~pg_modules.envs.CartPoleMaskedReset`'s two implementations of one CartPole step (the
same bits; ``SCALAR_PHYSICS_MAX_ENVS`` picks the scalar one up to 16 envs) on the same state,
numpy's the baseline. Collector cases:

* ``probabilistic`` policy: TorchRL's ``ProbabilisticActor`` (MLP 64x64 tanh -> logits ->
  ``torch.distributions.Categorical``, sampled, with its log-probability), like our categorical head;
* ``sampler`` policy: the same MLP in one ``TensorDictModule`` that samples with
  ``torch.multinomial`` (no distribution object, no log-probability);
* collector ``default``: ``Collector(env, policy, frames_per_batch=40)``;
  ``lean``: ``track_traj_ids=False``, ``return_same_td=True`` and a device-less env
  (``device=None``), so the collector neither tracks trajectory ids, nor casts every step to a
  storing device, nor clones each batch (the caller must use a batch before asking for the next).
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings

import gymnasium as gym
import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.modules import MLP, ProbabilisticActor

from pg_modules.app.builders.envs import make_env
from pg_modules.modules.precision import machine_line

ENV_ID = "CartPole-v1"
#: the fastest Collector settings found (with a device-less env)
LEAN = {"track_traj_ids": False, "return_same_td": True}


def gym_wrapper_env(num_envs: int):
    """The stock path: ``env.backend=gym_wrapper`` (GymWrapper + RewardSum + StepCounter)."""
    return make_env(OmegaConf.create({"backend": "gym_wrapper", "id": ENV_ID, "num_envs": num_envs}), seed=0)


def lean_env(num_envs: int, vectorization="auto", device="cpu"):
    """``env.backend=gym``; ``device=None`` makes it device-less (no per-step cast in the collector)."""
    cfg = OmegaConf.create({"backend": "gym", "id": ENV_ID, "num_envs": num_envs, "vectorization": vectorization})
    return make_env(cfg, seed=0, device=device)


def _mlp():
    return MLP(in_features=4, out_features=2, num_cells=[64, 64], activation_class=nn.Tanh)


def probabilistic_policy():
    torch.manual_seed(0)
    return ProbabilisticActor(
        TensorDictModule(_mlp(), in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        out_keys=["action"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


class _Sampler(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = _mlp()

    def forward(self, observation):
        logits = self.net(observation)
        return logits, torch.multinomial(logits.softmax(-1), 1).squeeze(-1)


def sampler_policy():
    torch.manual_seed(0)
    return TensorDictModule(_Sampler(), in_keys=["observation"], out_keys=["logits", "action"])


# ---------------------------------------------------------------- measured loops


class Timer:
    """Runs ``fn(steps)`` for about ``seconds``; returns (wall steps/s, CPU steps/s)."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def __call__(self, fn, frames_per_call: int) -> tuple[float, float]:
        fn(1)  # warm-up
        calls = 1
        while True:  # size the run
            t = time.perf_counter()
            fn(calls)
            dt = time.perf_counter() - t
            if dt > 0.05:
                break
            calls *= 4
        calls = max(1, int(calls * self.seconds / dt))
        wall, cpu = time.perf_counter(), time.process_time()
        fn(calls)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        frames = calls * frames_per_call
        return frames / wall, frames / cpu


def raw_vector(num_envs: int, mode: str):
    if mode == "vector_entry_point":
        venv = gym.make_vec(ENV_ID, num_envs, vectorization_mode="vector_entry_point")
    else:
        venv = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID)] * num_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    venv.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=(4096, num_envs))

    def run(n):
        for i in range(n):
            venv.step(actions[i % 4096])

    return run


def cartpole_physics(num_envs: int, scalar: bool):
    """One CartPole step's physics, :func:`_cartpole_physics_scalar` or ``_numpy``, on one fixed state."""
    from pg_modules.envs.gym_vector import _cartpole_physics_numpy, _cartpole_physics_scalar, make_vector_env

    venv = make_vector_env(ENV_ID, num_envs, vectorization="vector_entry_point")
    venv.reset(seed=0)
    cartpole = venv.unwrapped
    actions = np.random.default_rng(0).integers(0, 2, size=num_envs)
    physics = _cartpole_physics_scalar if scalar else _cartpole_physics_numpy

    def run(n):
        for _ in range(n):
            physics(cartpole, actions)

    return run


def torchrl_loop(env):
    """The collectors' env loop with random actions: ``step_and_maybe_reset``."""
    td = env.reset()
    actions = [env.action_spec.rand() for _ in range(256)]
    state = {"td": td}

    def run(n):
        td = state["td"]
        for i in range(n):
            td.set("action", actions[i % 256])
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td

    return run


def policy_only(policy, num_envs):
    from tensordict import TensorDict

    td = TensorDict({"observation": torch.randn(num_envs, 4)}, [num_envs])

    def run(n):
        with torch.no_grad():
            for _ in range(n):
                policy(td)

    return run


def collector_loop(env, policy, frames_per_batch, **kwargs):
    collector = Collector(
        env, policy, frames_per_batch=frames_per_batch, total_frames=-1, auto_register_policy_transforms=False, **kwargs
    )
    iterator = iter(collector)

    def run(n):
        for _ in range(n):
            next(iterator)

    return run, collector


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--frames-per-batch", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.5, help="length of one measurement")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore")
    import logging

    logging.getLogger("torchrl").setLevel(logging.WARNING)
    n, fpb = args.num_envs, args.frames_per_batch
    timer = Timer(args.seconds)

    cases = {}  # name -> (group, factory returning (fn, frames_per_call, cleanup))

    def add(name, group, factory):
        cases[name] = (group, factory)

    add("raw gymnasium CartPoleVectorEnv (vector_entry_point)", "random", lambda: (raw_vector(n, "vector_entry_point"), n, None))
    add("raw gymnasium SyncVectorEnv (same-step autoreset)", "random", lambda: (raw_vector(n, "sync"), n, None))
    add("GymWrapper+transforms (backend=gym_wrapper)", "random", lambda: (torchrl_loop(gym_wrapper_env(n)), n, None))
    add("GymVectorEnv vector_entry_point (backend=gym)", "random", lambda: (torchrl_loop(lean_env(n)), n, None))
    add("GymVectorEnv sync", "random", lambda: (torchrl_loop(lean_env(n, "sync")), n, None))
    add("CartPole physics: numpy arrays", "physics", lambda: (cartpole_physics(n, scalar=False), n, None))
    add("CartPole physics: Python floats", "physics", lambda: (cartpole_physics(n, scalar=True), n, None))
    add("policy forward only: probabilistic", "policy", lambda: (policy_only(probabilistic_policy(), n), n, None))
    add("policy forward only: sampler", "policy", lambda: (policy_only(sampler_policy(), n), n, None))

    def coll(env_fn, policy_fn, **kw):
        def factory():
            run, collector = collector_loop(env_fn(), policy_fn(), fpb, **kw)
            return run, fpb, collector.shutdown

        return factory

    add("Collector: GymWrapper, probabilistic, default", "collector", coll(lambda: gym_wrapper_env(n), probabilistic_policy))
    add("Collector: GymVectorEnv, probabilistic, default", "collector", coll(lambda: lean_env(n), probabilistic_policy))
    add(
        "Collector: GymVectorEnv, probabilistic, lean",
        "collector",
        coll(lambda: lean_env(n, device=None), probabilistic_policy, **LEAN),
    )
    add("Collector: GymWrapper, sampler, default", "collector", coll(lambda: gym_wrapper_env(n), sampler_policy))
    add("Collector: GymVectorEnv, sampler, default", "collector", coll(lambda: lean_env(n), sampler_policy))
    add("Collector: GymVectorEnv, sampler, lean", "collector", coll(lambda: lean_env(n, device=None), sampler_policy, **LEAN))

    results = {name: [] for name in cases}
    for rep in range(args.repeats):
        for name, (_, factory) in cases.items():
            fn, frames, cleanup = factory()
            results[name].append(timer(fn, frames))
            if cleanup is not None:
                cleanup()
        print(f"repeat {rep + 1}/{args.repeats} done", flush=True)

    med = {name: (statistics.median(r[0] for r in v), statistics.median(r[1] for r in v)) for name, v in results.items()}
    baselines = {
        "random": "GymWrapper+transforms (backend=gym_wrapper)",
        "physics": "CartPole physics: numpy arrays",
        "policy": "policy forward only: probabilistic",
        "collector": "Collector: GymWrapper, probabilistic, default",
    }
    print(f"\n{machine_line()}")
    print(f"CartPole-v1, {n} envs, frames_per_batch={fpb}, median of {args.repeats}")
    print(f"{'case':56s} {'wall steps/s':>12s} {'x':>6s} {'CPU steps/s':>12s} {'x':>6s}  {'us/vector-step (CPU)':>20s}")
    for group in ("random", "physics", "policy", "collector"):
        base = med[baselines[group]]
        for name, (g, _) in cases.items():
            if g != group:
                continue
            wall, cpu = med[name]
            print(f"{name:56s} {wall:12.0f} {wall / base[0]:6.2f} {cpu:12.0f} {cpu / base[1]:6.2f}  {n / cpu * 1e6:20.1f}")
        print()


if __name__ == "__main__":
    main()
