"""RMSprop's step on A2C Pong's parameters: PyTorch's ``torch.optim.RMSprop`` against ours.

Trains ``algo=a2c env=pong`` for ``--frames`` agent steps (the real trainer: its flat parameter
of the Nature CNN's 1.69M weights and its squared-gradient average, zeros and subnormal entries
as they come), then times one step of each optimizer from copies of that state with the last
batch's gradient (median over rounds in which the two take turns), checks that the two steps
give the same bits, and prints the average's zero and subnormal fractions, both times and the
ratio (ours: :class:`pg_modules.app.trainers.optim.RMSprop`; docs/design.md, "RMSprop's square
root").

    python benchmarks/optimizer_step.py [--frames 4000] [--threads 2] [--rounds 20]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout: python benchmarks/optimizer_step.py

from benchmarks import QUIET  # noqa: E402
from pg_modules.app.trainers.optim import RMSprop  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402


def trained_state(frames: int, threads: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict]:
    """The flat parameter, its gradient and squared-gradient average after ``frames`` agent
    steps of A2C on Pong, and the optimizer's settings."""
    from hydra import compose, initialize_config_dir

    from pg_modules.app.config import CONF_DIR
    from pg_modules.app.trainers import OnPolicyTrainer

    overrides = ["algo=a2c", "env=pong", f"total_frames={frames}", f"threads={threads}", *QUIET]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        trainer = OnPolicyTrainer(cfg, tmp)
        trainer.train()
    (flat,) = trainer.optimizer.param_groups[0]["params"]
    average = trainer.optimizer.state[flat]["square_avg"]
    settings = {k: trainer.optimizer.param_groups[0][k] for k in ("lr", "alpha", "eps")}
    return flat.detach().clone(), flat.grad.clone(), average.clone(), settings


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=4000, help="agent steps of A2C Pong before the timing")
    parser.add_argument("--threads", type=int, default=2, help="torch threads, of the training and the timing")
    parser.add_argument("--rounds", type=int, default=20, help="rounds in which the two optimizers take turns")
    args = parser.parse_args(argv)
    values, grad, average, settings = trained_state(args.frames, args.threads)
    torch.set_num_threads(args.threads)

    def stepper(kind):
        param = torch.nn.Parameter(values.clone())
        param.grad = grad
        optimizer = kind([param], **settings)
        optimizer.step()  # creates the state, then the trained one is put in
        optimizer.state[param]["square_avg"].copy_(average)

        def step():
            param.data.copy_(values)
            optimizer.state[param]["square_avg"].copy_(average)
            start = time.perf_counter()
            optimizer.step()
            return time.perf_counter() - start

        return step, param, optimizer

    candidates = {"torch.optim.RMSprop": stepper(torch.optim.RMSprop), "ours (pg_modules RMSprop)": stepper(RMSprop)}
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(args.rounds):
        for name, (step, _, _) in candidates.items():
            times[name].append(step())
    (_, theirs, their_optim), (_, mine, my_optim) = candidates.values()
    same = torch.equal(theirs, mine) and torch.equal(their_optim.state[theirs]["square_avg"], my_optim.state[mine]["square_avg"])
    tiny = torch.finfo(average.dtype).tiny
    print(machine_line())
    print(
        f"RMSprop step on A2C Pong's flat parameter ({values.numel():,} float32) after {args.frames} agent steps: "
        f"square_avg {float((average == 0).float().mean()):.1%} zeros, "
        f"{float(((average > 0) & (average < tiny)).float().mean()):.2%} subnormal; lr {settings['lr']}, "
        f"alpha {settings['alpha']}, eps {settings['eps']}"
    )
    medians = {name: statistics.median(ts) for name, ts in times.items()}
    for name, seconds in medians.items():
        print(f"  {name:<28s} {seconds * 1e3:7.3f} ms")
    print(f"same parameters and average after the step: {same}")
    print(f"ratio torch / ours: {medians['torch.optim.RMSprop'] / medians['ours (pg_modules RMSprop)']:.2f}x")


if __name__ == "__main__":
    main()
