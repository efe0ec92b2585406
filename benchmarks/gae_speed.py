"""GAE speed: our doubling scan against TorchRL's vectorised and loop GAE.

Times ``pg_modules.advantages.functional.generalized_advantage_estimate`` and TorchRL's
``vec_generalized_advantage_estimate`` and ``generalized_advantage_estimate`` on the
same random ``[envs, steps, 1]`` float32 batch with terminations and truncations
(median over rounds of consecutive calls after a warm-up, the candidates taking turns), checks that the three agree, and
prints the times and the ratio ours / best TorchRL.

    python benchmarks/gae_speed.py                      # [64 x 2048], 1 thread, CPU
    python benchmarks/gae_speed.py --threads 2 --device cuda
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torchrl.objectives.value import functional as torchrl_functional

from pg_modules.advantages import functional as ours
from pg_modules.modules.precision import machine_line


def make_batch(envs: int, steps: int, p_terminated: float, p_truncated: float, device: str, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    shape = (envs, steps, 1)
    value, next_value, reward = (torch.randn(shape, generator=generator) for _ in range(3))
    terminated = torch.rand(shape, generator=generator) < p_terminated
    truncated = (torch.rand(shape, generator=generator) < p_truncated) & ~terminated
    done = terminated | truncated
    return [t.to(device) for t in (value, next_value, reward, done, terminated)]


def median_seconds(candidates: dict, repeats: dict, rounds: int, device: str) -> dict:
    """Median wall time of one call of each candidate.

    Each candidate is timed over ``repeats[name]`` consecutive calls (warm caches, as
    ``timeit`` does), and the candidates take turns over ``rounds`` rounds so that a
    load change on the (shared) machine hits all of them alike.
    """

    def timed(fn):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        start = time.perf_counter()
        fn()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        return time.perf_counter() - start

    times = {name: [] for name in candidates}
    for _ in range(rounds):
        for name, fn in candidates.items():
            fn()  # warm-up
            times[name] += [timed(fn) for _ in range(repeats[name])]
    return {name: statistics.median(ts) for name, ts in times.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=2048)
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--lmbda", type=float, default=0.95)
    parser.add_argument("--p-terminated", type=float, default=0.01, help="per-step termination probability")
    parser.add_argument("--p-truncated", type=float, default=0.002, help="per-step truncation probability")
    parser.add_argument("--rounds", type=int, default=5, help="rounds in which the candidates take turns")
    parser.add_argument("--repeats", type=int, default=10, help="consecutive timed calls per candidate and round")
    parser.add_argument("--loop-repeats", type=int, default=3, help="the same for TorchRL's (slow) loop GAE")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    batch = make_batch(args.envs, args.steps, args.p_terminated, args.p_truncated, args.device)
    g, lm = args.gamma, args.lmbda
    candidates = {
        "ours (doubling scan)": lambda: ours.generalized_advantage_estimate(g, lm, *batch),
        "torchrl vec_generalized_advantage_estimate": lambda: torchrl_functional.vec_generalized_advantage_estimate(
            g, lm, *batch
        ),
        "torchrl generalized_advantage_estimate (loop)": lambda: torchrl_functional.generalized_advantage_estimate(g, lm, *batch),
    }
    with torch.no_grad():
        results = {name: fn()[0] for name, fn in candidates.items()}
        repeats = {name: args.loop_repeats if "loop" in name else args.repeats for name in candidates}
        seconds = median_seconds(candidates, repeats, args.rounds, args.device)

    done = batch[3]
    print(machine_line(args.device))
    print(
        f"GAE on [{args.envs} x {args.steps} x 1] float32, {args.device}, "
        f"{int(done.sum())} episode ends ({int((done & ~batch[4]).sum())} truncations)"
    )
    reference = results["torchrl generalized_advantage_estimate (loop)"]
    scale = float(reference.abs().max())
    for name, secs in seconds.items():
        diff = float((results[name] - reference).abs().max())
        print(f"  {name:<48s} {secs * 1e3:9.3f} ms   max |diff| vs loop {diff:.2e}")
    ours_name = "ours (doubling scan)"
    best_name = min((n for n in seconds if n != ours_name), key=seconds.get)
    print(
        f"  max |advantage| {scale:.2f}; all allclose(atol=1e-4 * max|A|): "
        f"{all(torch.allclose(r, reference, rtol=0, atol=1e-4 * scale) for r in results.values())}"
    )
    print(f"ratio ours / best TorchRL ({best_name}): {seconds[ours_name] / seconds[best_name]:.4f}")


if __name__ == "__main__":
    main()
