"""Speed of the Nature CNN actor-critic in float32 and under bfloat16 autocast (pg_modules' ``Autocast``).

Builds the usual Atari A2C/PPO model (``network=nature_cnn``: one shared trunk, a
categorical policy head over 6 actions and a value head) with
:func:`pg_modules.app.builders.modules.build_actor_critic`, once per precision from the same initial
weights, and times on the same uint8 ``[batch, 4, 84, 84]`` batch:

* an A2C update: :class:`pg_modules.objectives.A2CLoss` forward (actor and critic),
  ``backward``, one optimizer step (Adam, or ``--optim rmsprop``), in samples/s;
* inference: the collector's policy call (:func:`~pg_modules.modules.collection.collection_policy`,
  a sampled action and its log-probability, no grad) at ``--inference-batch`` (16), in samples/s.

Median over ``--rounds`` rounds, the two precisions taking turns within each round (a load
change on a shared machine hits both alike); prints both and the ratio bf16 / fp32 for each
thread count. Thread counts above the cores this process may use (``taskset``) are skipped.

    python benchmarks/precision_speed.py                     # 1 and 2 threads
    taskset -c 0 python benchmarks/precision_speed.py        # 1 thread only
    python benchmarks/precision_speed.py --threads 2 --rounds 5 --device cuda
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.app.builders.modules import build_actor_critic
from pg_modules.modules.collection import collection_policy
from pg_modules.modules.precision import machine_line
from pg_modules.objectives import A2CLoss

ACTIONS = 6


def build(precision: torch.dtype, device: str, seed: int = 0):
    torch.manual_seed(seed)
    network = OmegaConf.create({"name": "nature_cnn", "hidden": 512, "shared_trunk": True})
    head = OmegaConf.create({"name": "categorical"})
    observation = Bounded(0, 255, (4, 84, 84), dtype=torch.uint8)
    actor, critic = build_actor_critic(network, head, observation, Categorical(ACTIONS), precision=precision)
    return actor.to(device), critic.to(device)


def make_batch(batch: int, device: str, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randint(0, 256, (batch, 4, 84, 84), dtype=torch.uint8, generator=g),
            "action": torch.randint(0, ACTIONS, (batch,), generator=g),
            "advantage": torch.randn(batch, 1, generator=g),
            "value_target": torch.randn(batch, 1, generator=g),
        },
        [batch],
    ).to(device)


def updater(actor, critic, optim: str, data: TensorDict):
    loss = A2CLoss(actor, critic, entropy_coeff=0.01, critic_coeff=0.5)
    params = list(loss.parameters())
    optimizer = (
        torch.optim.Adam(params, lr=2.5e-4, eps=1e-5)
        if optim == "adam"
        else torch.optim.RMSprop(params, lr=7e-4, alpha=0.99, eps=1e-5)
    )

    def step():
        out = loss(data)
        total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        return total

    return step


def inferrer(actor, data: TensorDict):
    policy = collection_policy(actor)

    def step():
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            return policy(data.copy())

    return step


def seconds(fn, calls: int, device: str) -> float:
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return (time.perf_counter() - start) / calls


def compare(steps: dict, calls: int, rounds: int, device: str) -> dict:
    """Median seconds per call of each step function, the candidates taking turns each round."""
    for fn in steps.values():  # warm-up: allocator, oneDNN primitive caches
        for _ in range(2):
            fn()
    times = {name: [] for name in steps}
    for _ in range(rounds):
        for name, fn in steps.items():
            times[name].append(seconds(fn, calls, device))
    return {name: statistics.median(t) for name, t in times.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--batch", type=int, default=256, help="update batch")
    parser.add_argument("--inference-batch", type=int, default=16)
    parser.add_argument("--optim", choices=("adam", "rmsprop"), default="adam")
    parser.add_argument("--updates", type=int, default=3, help="updates per timed round")
    parser.add_argument("--inferences", type=int, default=50, help="policy calls per timed round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"device {args.device}, torch cpu capability {torch.backends.cpu.get_cpu_capability()}")
    models = {name: build(dtype, args.device) for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16))}
    with torch.no_grad():  # same initial weights (same seed; the wrapper changes names, not the order)
        for p32, p16 in zip(
            [*models["fp32"][0].parameters(), *models["fp32"][1].parameters()],
            [*models["bf16"][0].parameters(), *models["bf16"][1].parameters()],
            strict=True,
        ):
            assert torch.equal(p32, p16)
    batch = make_batch(args.batch, args.device)
    small = make_batch(args.inference_batch, args.device, seed=1).select("observation")

    machine_printed = False
    for threads in args.threads:
        if args.device == "cpu" and threads > cores:
            print(f"threads {threads}: skipped, only {cores} core(s) available to this process")
            continue
        torch.set_num_threads(threads)
        if not machine_printed:  # once, with the first thread count measured (each figure names its own)
            print(machine_line(args.device))
            machine_printed = True
        update = compare(
            {name: updater(*copy.deepcopy(model), args.optim, batch) for name, model in models.items()},
            args.updates,
            args.rounds,
            args.device,
        )
        infer = compare(
            {name: inferrer(model[0], small) for name, model in models.items()}, args.inferences, args.rounds, args.device
        )
        for what, times, n in (
            (f"A2C update ({args.optim}), batch {args.batch}", update, args.batch),
            (f"policy inference, batch {args.inference_batch}", infer, args.inference_batch),
        ):
            fp32, bf16 = n / times["fp32"], n / times["bf16"]
            print(
                f"threads {threads}: {what}: fp32 {fp32:,.0f} samples/s, bf16 {bf16:,.0f} samples/s, bf16/fp32 {bf16 / fp32:.2f}x"
            )


if __name__ == "__main__":
    main()
