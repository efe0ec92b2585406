"""Collection with one torch thread against the run's threads, batch by batch in one trainer.

Builds the trainer of ``train.py algo=<algo> env=<env> threads=<--threads>`` and iterates its
collector, each batch collected with either one torch thread or ``--threads`` (which one first
alternating from round to round), then updated with ``--threads`` as the trainer does. Prints the
median collection and update time per agent step of each, the ratio of the collection times
and that of collection and update together (``collector.threads=auto`` takes 1 for
``env=pong``). The two take turns in one process, so that the machine's slower spells fall on both
alike.

    python benchmarks/collection_threads.py [--algo a2c] [--env pong] [--threads 2] [--rounds 40] [override ...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout: python benchmarks/collection_threads.py

from benchmarks import QUIET  # noqa: E402
from pg_modules.app.trainers import OnPolicyTrainer  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="a2c")
    parser.add_argument("--env", default="pong")
    parser.add_argument("--threads", type=int, default=2, help="the run's threads (the updates', and the other collection's)")
    parser.add_argument("--rounds", type=int, default=40, help="batches of each (REINFORCE Pong: ~10k agent steps each)")
    parser.add_argument("--warmup", type=int, default=2, help="rounds left out of the medians")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides")
    args = parser.parse_args(argv)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        cfg = compose(
            "config",
            overrides=[
                f"algo={args.algo}",
                f"env={args.env}",
                f"threads={args.threads}",
                *QUIET,
                "total_frames=4000000000",
                *args.overrides,
            ],
        )
    trainer = OnPolicyTrainer(cfg, tempfile.mkdtemp(prefix="collection_threads_"))
    print(machine_line(), f"; precision {trainer.precision}", flush=True)
    counts = (1, args.threads)
    collection: dict[int, list[float]] = {count: [] for count in counts}
    update: dict[int, list[float]] = {count: [] for count in counts}
    batches = iter(trainer.collector)
    for round_ in range(args.rounds + args.warmup):
        for count in counts if round_ % 2 else counts[::-1]:
            torch.set_num_threads(count)
            start = time.perf_counter()
            batch = next(batches)
            collected = time.perf_counter()
            torch.set_num_threads(args.threads)
            trainer._update(batch, trainer.frames)
            done = time.perf_counter()
            if round_ >= args.warmup:
                collection[count].append((collected - start) / batch.numel() * 1e6)
                update[count].append((done - collected) / batch.numel() * 1e6)
    print(f"algo={args.algo} env={args.env}, updates at {args.threads} threads, {args.rounds} batches of each:")
    for count in counts:
        print(
            f"  collection at {count} thread{'s' if count > 1 else ''}: {statistics.median(collection[count]):.0f} us "
            f"per agent step (update after it {statistics.median(update[count]):.0f} us)"
        )
    ratio = statistics.median(collection[1]) / statistics.median(collection[args.threads])
    print(f"  collection time at 1 thread / at {args.threads}: {ratio:.2f}")
    whole = {count: statistics.median(collection[count]) + statistics.median(update[count]) for count in counts}
    print(f"  collection + update with 1 collection thread / with {args.threads}: {whole[1] / whole[args.threads]:.2f}")


if __name__ == "__main__":
    main()
