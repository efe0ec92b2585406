"""A2C on CartPole-v1 against Stable-Baselines3's A2C, same hyperparameters, in one run.

SB3 ``A2C("MlpPolicy")`` with its defaults (8 envs, n_steps 5, RMSprop lr 7e-4, gamma
0.99, gae_lambda 1, ent 0, vf 0.5, max_grad_norm 0.5, separate 64-64 tanh actor and
critic) and ``train.py algo=a2c env=cartpole`` (the same settings: conf/algo/a2c.yaml,
conf/tuned/a2c_cartpole.yaml), 100k env steps each, seeds taking turns, and which of the
two runs first alternating from seed to seed (ours first on the first seed), so that a slower
spell of a shared machine falls on both alike. Ours runs with ``threads=<--threads>`` (default
``auto``, what a user's run does), SB3 with the torch threads our last run resolved. Prints the
steps/s of both (training time, the final evaluation excluded) and their ratio per seed, the
median of each and of the per-seed ratios, and the final deterministic 10-episode evaluation of
both. Also the medians of where one iteration's time (8 envs x 5 steps, one update) goes: ours
between the collector's batch and ``_update``, SB3's between its ``collect_rollouts`` (which
also computes the values and GAE) and ``train``. Goal: ratio >= 1.4, ours reaching 475 in at
least 4 of 5 seeds. SB3 is a benchmark-only extra (``pip install -e .[bench]``).

    python benchmarks/a2c_cartpole_sb3.py --seeds 0 1 2 3 4 [--frames 100000] [--threads auto] [override ...]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

from hydra import compose, initialize_config_dir

from pg_modules.modules.precision import machine_line

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def timed(owner, name: str, seconds: list[float]) -> None:
    """Wraps the method ``name`` of the object ``owner`` so that each call adds its wall time to ``seconds[0]``."""
    method = getattr(owner, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            seconds[0] += time.perf_counter() - start

    setattr(owner, name, wrapper)


def run_ours(seed: int, frames: int, threads: str, overrides: list[str]) -> tuple[float, float, str, tuple[float, float]]:
    """(steps/s, final evaluation, how the threads and the precision were chosen, (ms per iteration
    outside ``_update``: collection and the loop, ms in ``_update``)) of one run of ours."""
    from pg_modules.app.trainers import OnPolicyTrainer

    with initialize_config_dir(config_dir=os.path.join(ROOT, "conf"), version_base=None):
        cfg = compose(
            "config",
            overrides=[
                "algo=a2c",
                "env=cartpole",
                f"seed={seed}",
                f"total_frames={frames}",
                "eval.interval_frames=0",
                "eval.episodes=10",
                "eval.stop_when_solved=false",
                "checkpoint.interval_frames=0",
                "logger.progress_bar=false",
                f"threads={threads}",
                *overrides,
            ],
        )
    with tempfile.TemporaryDirectory(prefix="a2c_bench_") as run_dir:
        trainer = OnPolicyTrainer(cfg, run_dir)
        update = [0.0]
        timed(trainer, "_update", update)
        result = trainer.train()  # its fps covers collection and updates, not the final evaluation
    iteration_ms = 1e3 * result["frames"] / result["fps"] / result["updates"]
    update_ms = 1e3 * update[0] / result["updates"]
    split = (iteration_ms - update_ms, update_ms)
    return result["fps"], result["eval_reward"], f"{trainer.threads_note}; {trainer.precision_note}", split


def require_sb3() -> None:
    """Exit with one line naming what to install when Stable-Baselines3 does not import."""
    from pg_modules.utils import missing_package

    hint = missing_package("benchmarks/a2c_cartpole_sb3.py", "stable_baselines3", install='pip install -e ".[bench]"')
    if hint is not None:
        sys.exit(hint)


def run_sb3(seed: int, frames: int) -> tuple[float, float, tuple[float, float]]:
    """(steps/s, final evaluation, (ms per iteration in ``collect_rollouts``, ms in ``train``)) of one SB3 run."""
    from stable_baselines3 import A2C
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.logger import Logger

    env = make_vec_env("CartPole-v1", n_envs=8, seed=seed)
    model = A2C("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    # verbose=0's logger (no outputs), without the empty /tmp/SB3-<time> folder of each learn()
    model.set_logger(Logger(None, []))
    collect, train = [0.0], [0.0]
    timed(model, "collect_rollouts", collect)
    timed(model, "train", train)
    start = time.perf_counter()
    model.learn(total_timesteps=frames)
    fps = frames / (time.perf_counter() - start)
    iterations = model.num_timesteps / (model.n_envs * model.n_steps)
    eval_env = make_vec_env("CartPole-v1", n_envs=1, seed=seed + 1_000_003)
    mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True)
    return fps, mean, (1e3 * collect[0] / iterations, 1e3 * train[0] / iterations)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--threads", default="auto", help="our run's threads= (auto, N, 0); SB3 gets the count ours resolved")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for our run")
    args = parser.parse_args()
    require_sb3()
    ours, sb3 = [], []
    for turn, seed in enumerate(args.seeds):
        if turn % 2 == 0:
            ours.append(run_ours(seed, args.frames, args.threads, args.overrides))
        sb3.append(run_sb3(seed, args.frames))  # in this process: with the torch threads our last run set
        if turn % 2 == 1:
            ours.append(run_ours(seed, args.frames, args.threads, args.overrides))
        print(
            f"seed {seed}: ours {ours[-1][0]:,.0f} steps/s, eval {ours[-1][1]:.1f} | "
            f"SB3 {sb3[-1][0]:,.0f} steps/s, eval {sb3[-1][1]:.1f} | ratio {ours[-1][0] / sb3[-1][0]:.2f} "
            f"({'ours' if turn % 2 == 0 else 'SB3'} first)",
            flush=True,
        )
    ours_fps, sb3_fps = statistics.median(o[0] for o in ours), statistics.median(s[0] for s in sb3)
    paired = statistics.median(o[0] / s[0] for o, s in zip(ours, sb3, strict=True))
    solved = sum(o[1] >= 475 for o in ours)
    print(machine_line())  # after the runs: torch's threads are those both used
    print(f"ours: {ours[-1][2]}; SB3 float32, the same threads")
    print(
        f"median steps/s: ours {ours_fps:,.0f}, SB3 {sb3_fps:,.0f}, ratio {ours_fps / sb3_fps:.2f}; "
        f"median per-seed ratio {paired:.2f} (goal >= 1.4)"
    )
    print(f"final eval >= 475: ours {solved}/{len(ours)} seeds (goal >= 4), SB3 {sum(s[1] >= 475 for s in sb3)}/{len(sb3)}")
    ours_split = [statistics.median(o[3][part] for o in ours) for part in (0, 1)]
    sb3_split = [statistics.median(s[2][part] for s in sb3) for part in (0, 1)]
    print(
        f"ms per iteration (median over seeds): ours collection and loop {ours_split[0]:.2f} + update {ours_split[1]:.2f} "
        f"= {sum(ours_split):.2f}; SB3 collect_rollouts {sb3_split[0]:.2f} + train {sb3_split[1]:.2f} = {sum(sb3_split):.2f}; "
        f"collection {sb3_split[0] / ours_split[0]:.2f}x SB3's, update {sb3_split[1] / ours_split[1]:.2f}x"
    )


if __name__ == "__main__":
    main()
