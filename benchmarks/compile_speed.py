"""Compiled loss speed: ``torch.compile(loss, fullgraph=True)`` forward + backward, ours against TorchRL's.

Builds one actor and one critic, hands deep copies (same weights) to our loss and to
TorchRL's loss of the same name, compiles both with ``fullgraph=True`` (a graph break
fails the run) and times ``loss(batch)``, the sum of its ``loss_*`` entries and
``backward()`` on the same minibatch, advantage precomputed (an epoch loop's call).
The two take turns step by step (the first alternating); the medians are printed with
their ratio ours / TorchRL's, the median and quartiles of the step-by-step ratios, and the
largest difference between their losses (the same numbers, or the run fails).

Cases (``--case``): ``atari`` is a PPO minibatch of 256 stacked 4x84x84 uint8 frames
through the Nature CNN (actor and critic each their own, 6 actions); ``cartpole`` is a
minibatch of 64 CartPole observations through 64-64 tanh MLPs (2 actions).

    python benchmarks/compile_speed.py                        # both cases, ClipPPOLoss, 2 threads
    python benchmarks/compile_speed.py --case cartpole --loss A2CLoss
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import torch
import torchrl.objectives as torchrl_objectives
from tensordict import TensorDict
from torchrl.data import Categorical

import pg_modules.objectives as our_objectives
from pg_modules.modules import categorical_actor, mlp, nature_cnn, value_critic
from pg_modules.modules.precision import machine_line

CASES = {
    # name: (batch, observation shape, observation dtype, actions)
    "atari": (256, (4, 84, 84), torch.uint8, 6),
    "cartpole": (64, (4,), torch.float32, 2),
}
LOSSES = ("ClipPPOLoss", "PPOLoss", "A2CLoss", "ReinforceLoss")


def networks(case: str):
    _, shape, _, actions = CASES[case]
    if case == "atari":
        return nature_cnn(actions, shape), nature_cnn(1, shape)
    return mlp(shape[0], actions, [64, 64], "tanh"), mlp(shape[0], 1, [64, 64], "tanh")


def make_batch(case: str, seed: int = 0) -> TensorDict:
    size, shape, dtype, actions = CASES[case]
    generator = torch.Generator().manual_seed(seed)
    if dtype == torch.uint8:
        observation = torch.randint(0, 256, (size, *shape), generator=generator, dtype=torch.uint8)
    else:
        observation = torch.randn(size, *shape, generator=generator)
    return TensorDict(
        {
            "observation": observation,
            "action": torch.randint(0, actions, (size,), generator=generator),
            "action_log_prob": -torch.rand(size, generator=generator) - 1.0,
            "advantage": torch.randn(size, 1, generator=generator),
            "value_target": torch.randn(size, 1, generator=generator),
            "state_value": torch.randn(size, 1, generator=generator),
        },
        [size],
    )


def build(case: str, loss_name: str):
    """Our loss and TorchRL's, each on its own copy of the same actor and critic."""
    torch.manual_seed(0)
    _, _, _, actions = CASES[case]
    actor_net, critic_net = networks(case)
    actor, critic = categorical_actor(actor_net, Categorical(actions)), value_critic(critic_net)
    losses = {}
    for name, module in (("ours", our_objectives), ("torchrl", torchrl_objectives)):
        kwargs = {"critic_network": copy.deepcopy(critic)}
        losses[name] = getattr(module, loss_name)(copy.deepcopy(actor), **kwargs)
    return losses


def step(loss):
    out = loss(BATCH)
    total = sum(value for key, value in out.items() if key.startswith("loss_"))
    total.backward()
    return out


def main(argv=None):
    global BATCH
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", choices=[*CASES, "all"], default="all")
    parser.add_argument("--loss", choices=LOSSES, default="ClipPPOLoss")
    parser.add_argument("--rounds", type=int, default=5, help="rounds in which the two take turns")
    parser.add_argument("--repeats", type=int, default=10, help="consecutive timed steps per loss and round")
    parser.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    parser.add_argument("--eager", action="store_true", help="time the losses uncompiled instead")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(machine_line("cpu"))
    for case in CASES if args.case == "all" else [args.case]:
        BATCH = make_batch(case)
        losses = build(case, args.loss)
        runs = {name: loss if args.eager else torch.compile(loss, fullgraph=True) for name, loss in losses.items()}
        compile_seconds, outputs = {}, {}
        for name, run in runs.items():
            start = time.perf_counter()
            outputs[name] = step(run)
            compile_seconds[name] = time.perf_counter() - start
        diff = max(
            float((outputs["ours"][key] - outputs["torchrl"][key]).detach().abs().max())
            for key in outputs["torchrl"].keys()
            if key.startswith("loss_")
        )
        times: dict[str, list[float]] = {name: [] for name in runs}
        for round_ in range(args.rounds):
            for run in runs.values():
                step(run)  # warm-up after the other one ran
            for repeat in range(args.repeats):
                # step by step in turn, the first alternating: a load change hits both alike
                order = list(runs.items()) if (round_ + repeat) % 2 == 0 else list(runs.items())[::-1]
                for name, run in order:
                    start = time.perf_counter()
                    step(run)
                    times[name].append(time.perf_counter() - start)
            for loss in losses.values():
                loss.zero_grad(set_to_none=True)
        paired = sorted(mine / theirs for mine, theirs in zip(times["ours"], times["torchrl"], strict=True))
        median = {name: statistics.median(ts) for name, ts in times.items()}
        size, shape, dtype, _ = CASES[case]
        mode = "eager" if args.eager else "torch.compile(fullgraph=True)"
        print(
            f"{args.loss} {mode}, {case}: minibatch {size} x {tuple(shape)} {dtype}, forward + backward, {args.threads} threads"
        )
        for name in runs:
            print(f"  {name:<8s} {median[name] * 1e3:9.3f} ms   (first call, compile included: {compile_seconds[name]:.1f} s)")
        print(f"  max |loss difference| ours vs torchrl: {diff:.2e}")
        quartiles = statistics.quantiles(paired, n=4)
        print(
            f"  step-by-step ratios ours / torchrl: median {statistics.median(paired):.3f}, quartiles {quartiles[0]:.3f}-{quartiles[2]:.3f}"
        )
        print(f"ratio ours / torchrl ({case}): {median['ours'] / median['torchrl']:.3f}")
        if diff > 1e-4:
            raise SystemExit(f"the losses differ by {diff:.2e}: not the same computation")


BATCH: TensorDict

if __name__ == "__main__":
    main()
