"""The Pong training pipelines end to end: cost per agent step of each stage, before and after.

Two pipelines, each built from its composed Hydra config by :class:`~pg_modules.app.trainers.OnPolicyTrainer`'s
constructor (so with the shipped factories: ``make_env``, ``build_model``, ``build_loss``,
``make_collector``) and measured in one run:

* ``reinforce``: ``train.py algo=reinforce env=pong`` (Karpathy's recipe: 32 envs, raw RGB frames
  -> 80x80 difference frames, 6400-200-1 Bernoulli net, batches of 10 whole episodes, RMSprop);
* ``ppo``: ``train.py algo=ppo env=pong`` (standard Atari setup: 8 envs, 84x84x4, episodic life;
  Nature CNN with one trunk for policy and value; 8 x 128 steps per batch, GAE, 4 epochs x 4
  minibatches of 256, Adam).

Two versions of each:

* ``before``: the previous pipeline, still buildable: TorchRL's ``GymWrapper`` over the same native
  ALE vector env (``make_pong_env(backend="ale_vector_gym_wrapper")`` for REINFORCE,
  ``benchmarks.ale_reference.ale_gym_wrapper_env`` for PPO, with ``RewardSum`` / ``StepCounter``;
  the PPO one without the life-loss ``terminated``, which only AleVectorEnv derives: the same
  steps otherwise), ``precision=float32``; for PPO also the shared trunk run twice per loss step (the loss's
  ``_shared_trunk`` patched to ``None``) and the critic run on every next state
  (``temporal_difference.REUSE_NEXT_STATE_FEATURES`` set out of reach);
* ``after``: the shipped pipeline: :class:`~pg_modules.envs.ale.AleVectorEnv` (device-less for
  PPO, as the trainer builds it), ``precision=auto`` (bfloat16 autocast of the image networks
  only where the CPU has AMX; on a CPU with AVX-512 bf16 but no AMX ``auto`` stays float32, as
  it does without either: ``train.py precision=bfloat16`` forces bf16 there, this script does
  not; each report names the precision it ran), one trunk pass per loss step, the estimator
  skipping next states that are the next step's states.

Rows, in microseconds per agent step (one agent step = one sub-env step = 4 emulator frames):

* ``raw native env``: ale_py's ``AtariVectorEnv`` with the same settings stepping pre-drawn
  random actions, no TorchRL: the limit;
* ``env overhead``: the pipeline's TorchRL env (``step_and_maybe_reset`` with pre-drawn random
  actions; for REINFORCE with Karpathy's transforms) minus the raw env;
* ``policy forward``: the collector's policy (the trainer's ``collection_policy``) on the
  collector's carrier tensordict (batch ``[num_envs]``), no grad, exploration RANDOM, per call
  divided by ``num_envs``: float32 before, the run's precision after;
* ``collector bookkeeping``: what the trainer's TorchRL ``Collector`` (that env and policy) adds
  to them: its per-step loop (a ``rollout()`` of ``frames_per_batch`` frames minus the env and
  the policy, measured by turns with them) plus its per-batch work outside ``rollout()`` (clone,
  and in REINFORCE's episodes mode the assembly of whole episodes), timed while iterating the
  collector from its start for ``--seconds`` (at least one batch; REINFORCE's first batch of 10
  whole episodes takes ~30k agent steps);
* ``update``: the trainer's ``_update`` on a batch the collector gave (REINFORCE: the Monte-Carlo
  returns, loss, backward, clip, RMSprop step on the whole batch; PPO: the value estimator once,
  then 4 epochs x 4 minibatches of loss / backward / clip / Adam step), divided by the batch's
  agent steps; for PPO also the value estimator's part of it;
* ``total`` and the end-to-end rate it implies (1e6 / total, agent steps/s), its ratio to the
  raw env's rate (REINFORCE's goal: >= 0.6), and, for ``after``, the rate of a short real
  ``OnPolicyTrainer.train()`` (its returned ``fps``: collection and updates, no evaluation or
  checkpoint inside the timed loop).

Times are this process's CPU time (all its threads: the native env's workers, torch's, Python's)
per agent step: what the pipeline alone on its cores would take. The wall-clock columns beside
them agree only on an otherwise idle machine (other processes on the same cores stretch them;
each pipeline's last line says what share of a core the run got). The raw env, both TorchRL
envs, both policies and both collector loops take turns (``--rounds`` rounds, median), so that a
load change hits them alike. Torch runs ``--threads`` threads, the native env its automatic count (one
per usable core, at most ``num_envs``): pin the process for single-core figures. Defaults: about
2 minutes per pipeline on one idle core (REINFORCE's ~30k-step batches set its length).

    OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/pong_pipeline.py
    python benchmarks/pong_pipeline.py --pipelines ppo --seconds 6 --threads 2
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from torchrl.envs import ExplorationType, set_exploration_type  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# run from a checkout: python benchmarks/pong_pipeline.py (first on the path: TorchRL's wheel installs a
# top-level ``benchmarks`` namespace package of its own)
sys.path.insert(0, str(ROOT))

from benchmarks import QUIET  # noqa: E402
from benchmarks.ale_reference import ale_gym_wrapper_env, make_ale_vector_env, make_pong_env  # noqa: E402
from pg_modules.advantages import temporal_difference  # noqa: E402
from pg_modules.app.builders.envs import ATARI_KEYS, atari_game  # noqa: E402
from pg_modules.app.trainers import on_policy  # noqa: E402
from pg_modules.app.trainers.on_policy import OnPolicyTrainer  # noqa: E402
from pg_modules.envs.ale import make_native_vector_env  # noqa: E402
from pg_modules.modules.precision import machine_line  # noqa: E402

PIPELINES = {
    "reinforce": {
        "overrides": ["algo=reinforce", "env=pong"],
        "title": "REINFORCE Pong (algo=reinforce env=pong: 32 envs, Karpathy 80x80 difference frames, "
        "6400-200-1 net, batches of 10 episodes)",
        # the 32 envs end their first games about together: with seed 0, batches at 30.7k, 34.8k
        # and 38.9k frames (~9-11k steps each), the next one at ~63k; stopping at the third keeps
        # the frames trained on (~30k) close to the frames collected (~39k)
        "real_frames": 36_000,
    },
    "ppo": {
        "overrides": ["algo=ppo", "env=pong"],
        "title": "PPO Pong (algo=ppo env=pong: 8 envs 84x84x4, Nature CNN shared trunk, 8 x 128 steps, "
        "4 epochs x 4 minibatches of 256)",
        "real_frames": 8 * 1024,  # eight batches
    },
}
VARIANTS = ("before", "after")
_NO_REUSE = 1 << 62  # REUSE_NEXT_STATE_FEATURES out of reach: the critic on every next state


def compose_config(pipeline: str, variant: str, threads: int, overrides=()):
    precision = "float32" if variant == "before" else "auto"
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base=None):
        return compose(
            "config",
            overrides=[
                *PIPELINES[pipeline]["overrides"],
                f"precision={precision}",
                f"threads={threads}",
                *QUIET,
                *overrides,
            ],
        )


def _native_atari_kwargs(env_cfg) -> dict:
    """The native env's settings of an ``atari`` env config (episodic life is ours, not the native env's)."""
    kwargs = {key: (default if env_cfg.get(key, None) is None else env_cfg.get(key)) for key, default in ATARI_KEYS.items()}
    kwargs.pop("episodic_life")
    return kwargs


def before_env(env_cfg, *, seed: int = 0, **_):
    """The previous path of an env config (the trainer's ``make_env`` call): TorchRL's GymWrapper
    over the same native vector env, on the CPU device (the old trainer's)."""
    if env_cfg.backend == "pong":
        return make_pong_env(
            env_id=env_cfg.id,
            num_envs=env_cfg.num_envs,
            seed=seed,
            frameskip=env_cfg.frameskip,
            repeat_action_probability=env_cfg.repeat_action_probability,
            action_subset=tuple(env_cfg.action_subset),
            backend="ale_vector_gym_wrapper",
            device="cpu",
        )
    venv = make_native_vector_env(atari_game(env_cfg), env_cfg.num_envs, **_native_atari_kwargs(env_cfg))
    return ale_gym_wrapper_env(venv, seed=seed, device="cpu")


def raw_env(env_cfg):
    """``(native vector env, pre-drawn numpy actions)`` with the settings of ``env_cfg``."""
    rng = np.random.default_rng(0)
    if env_cfg.backend == "pong":
        venv = make_ale_vector_env(
            env_id=env_cfg.id,
            num_envs=env_cfg.num_envs,
            frameskip=env_cfg.frameskip,
            repeat_action_probability=env_cfg.repeat_action_probability,
        )
        subset = np.asarray(env_cfg.action_subset, dtype=np.int64)
        actions = subset[rng.integers(0, len(subset), size=(4096, env_cfg.num_envs))]
    else:
        venv = make_native_vector_env(atari_game(env_cfg), env_cfg.num_envs, **_native_atari_kwargs(env_cfg))
        actions = rng.integers(0, int(venv.single_action_space.n), size=(4096, env_cfg.num_envs))
    venv.reset(seed=0)
    return venv, actions


def build_trainer(pipeline: str, variant: str, threads: int, run_dir: str, overrides=()) -> OnPolicyTrainer:
    """The trainer of one pipeline version; ``before`` gets the GymWrapper env and, for PPO, the
    old two-pass trunk (the loss's ``_shared_trunk`` -> ``None``)."""
    cfg = compose_config(pipeline, variant, threads, overrides)
    patch = _patched(on_policy, "make_env", before_env) if variant == "before" else contextlib.nullcontext()
    with patch:
        trainer = OnPolicyTrainer(cfg, run_dir)
    if variant == "before":
        base = trainer.env
        while hasattr(base, "base_env"):
            base = base.base_env
        if type(base).__name__ != "GymWrapper":  # the patch missed: the trainer builds its env elsewhere
            raise RuntimeError(f"the 'before' trainer got a {type(base).__name__} env, not the GymWrapper path")
        trainer.loss.__dict__["_shared_trunk"] = lambda: None  # the critic runs the trunk again
    return trainer


@contextlib.contextmanager
def _patched(owner, name: str, value):
    old = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, old)


def old_estimator(variant: str):
    """``before``: the estimator without the next-state reuse (the critic on all of them)."""
    if variant == "before":
        return _patched(temporal_difference, "REUSE_NEXT_STATE_FEATURES", _NO_REUSE)
    return contextlib.nullcontext()


# ---------------------------------------------------------------------------- timing
_START = None


def log(message: str) -> None:
    """A progress line on stderr: wall and CPU seconds since the start of the run."""
    if _START is not None:
        wall, cpu = _START.elapsed()
        print(f"[{wall:6.1f} s wall, {cpu:6.1f} s CPU] {message}", file=sys.stderr, flush=True)


class Clock:
    """Wall time and this process's CPU time (all its threads: the native env's workers, torch's, Python)."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def elapsed(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def interleaved(cases: dict, rounds: int, warmup: int = 2) -> dict:
    """``{name: (wall, CPU) median seconds per agent step}`` of ``{name: (fn, agent steps per call,
    chunk seconds)}``: ``rounds`` rounds in which every case runs one timed chunk (calls until its
    chunk seconds have passed; 0: one call, no warm-up), the cases taking turns."""
    for fn, _, chunk in cases.values():
        for _ in range(warmup if chunk else 0):  # chunk 0: warmed up by the caller
            fn()
    times = {name: ([], []) for name in cases}
    for _ in range(rounds):
        for name, (fn, steps, chunk) in cases.items():
            calls, clock = 0, Clock()
            while True:
                fn()
                calls += 1
                if time.perf_counter() - clock.wall >= chunk:
                    break
            wall, cpu = clock.elapsed()
            times[name][0].append(wall / (calls * steps))
            times[name][1].append(cpu / (calls * steps))
    return {name: (statistics.median(w), statistics.median(c)) for name, (w, c) in times.items()}


def env_stepper(env, num_envs: int):
    """``step_and_maybe_reset`` with pre-drawn random actions, as the collector calls it."""
    n = int(env.action_spec.space.n)
    actions = torch.randint(0, n, (1024, num_envs), generator=torch.Generator().manual_seed(0))
    state = {"td": env.reset(), "t": 0}

    def step():
        td = state["td"]
        td.set("action", actions[state["t"] % len(actions)])
        _, state["td"] = env.step_and_maybe_reset(td)
        state["t"] += 1

    return step


def raw_stepper(venv, actions):
    state = {"t": 0}

    def step():
        venv.step(actions[state["t"] % len(actions)])
        state["t"] += 1

    return step


def policy_caller(trainer: OnPolicyTrainer):
    """The collector's policy on (a copy of) the collector's carrier, as its rollout calls it."""
    collector = trainer.collector
    carrier = getattr(collector, "_carrier", None)
    td = (carrier if carrier is not None else trainer.env.reset()).clone()
    policy = getattr(collector, "_wrapped_policy", collector.policy)
    exploration = getattr(collector, "exploration_type", ExplorationType.RANDOM)

    def call():
        with torch.no_grad(), set_exploration_type(exploration):
            policy(td)

    return call


def first_batches(trainer: OnPolicyTrainer, seconds: float) -> tuple[tuple[float, float], object, int]:
    """Iterates the trainer's collector from its start until ``seconds`` have passed (at a batch
    boundary, at least one batch): ``((wall, CPU) seconds per agent step spent outside its
    ``rollout()`` calls, the last batch (cloned), batches)``. Outside ``rollout()`` (the per-step
    loop) the iterator does its per-batch work: clone, frame count and, in episodes mode, the
    assembly of whole episodes. Agent steps: the collector's own count (``_frames``)."""
    collector = trainer.collector
    rollout, inside = collector.rollout, [0.0, 0.0]

    def timed_rollout():
        clock = Clock()
        try:
            return rollout()
        finally:
            wall, cpu = clock.elapsed()
            inside[0] += wall
            inside[1] += cpu

    collector.rollout = timed_rollout
    frames0 = collector._frames
    batches, batch = 0, None
    clock = Clock()
    try:
        for out in collector:
            batches += 1
            wall, cpu = clock.elapsed()
            batch = out.clone()  # a steps-mode collector refills the same tensordict
            if wall >= seconds:
                break
    finally:
        del collector.rollout
    frames = collector._frames - frames0
    return ((wall - inside[0]) / frames, (cpu - inside[1]) / frames), batch, batches


def rollout_caller(trainer: OnPolicyTrainer):
    """``(one Collector.rollout(), its agent steps)``: the collector's per-step loop over a batch's
    frames (policy, env, carrier and storage bookkeeping); one untimed call counts the steps."""
    collector = trainer.collector
    return collector.rollout, collector.rollout().numel()


def update_time(trainer: OnPolicyTrainer, batch, variant: str, seconds: float) -> tuple[float, float]:
    """``(wall, CPU)`` seconds per agent step of the trainer's ``_update`` on (shallow copies of)
    ``batch``: one untimed warm-up call (a [envs, 32] slice of a PPO batch: the same minibatch
    shapes), then calls until ``seconds`` (at least one)."""
    warm = batch[:, :32] if batch.ndim == 2 and batch.shape[1] > 32 else batch
    with old_estimator(variant):
        trainer._update(warm.copy(), trainer.frames)  # oneDNN primitives, optimizer state
        calls, clock = 0, Clock()
        while True:
            trainer._update(batch.copy(), trainer.frames)  # the loss writes its advantage into the copy
            calls += 1
            wall, cpu = clock.elapsed()
            if wall >= seconds:
                break
    return wall / (calls * batch.numel()), cpu / (calls * batch.numel())


def estimator_time(trainer: OnPolicyTrainer, batch, variant: str, seconds: float) -> tuple[float, float]:
    """``(wall, CPU)`` seconds per agent step of the part of a PPO update that runs the value
    estimator on the batch (``_update``'s ``loss.value_estimator(batch)`` under no grad)."""
    with old_estimator(variant), torch.no_grad():
        trainer.loss.value_estimator(batch.copy())
        calls, clock = 0, Clock()
        while True:
            trainer.loss.value_estimator(batch.copy())
            calls += 1
            wall, cpu = clock.elapsed()
            if wall >= seconds:
                break
    return wall / (calls * batch.numel()), cpu / (calls * batch.numel())


def real_rate(pipeline: str, threads: int, frames: int) -> tuple[float, float, int, int]:
    """``(fps, CPU fps, frames, updates)`` of a short real ``OnPolicyTrainer.train()`` of the shipped
    pipeline: its returned ``fps`` (wall clock, collection and updates), and its frames over the CPU
    time from the call to the end of its last update (the final evaluation and save left out, as
    in ``fps``)."""
    with tempfile.TemporaryDirectory(prefix=f"pong_pipeline_{pipeline}_") as tmp:
        trainer = OnPolicyTrainer(compose_config(pipeline, "after", threads, [f"total_frames={frames}"]), tmp)
        update, last = trainer._update, {}

        def timed_update(batch, frames_before_batch):
            out = update(batch, frames_before_batch)
            last["cpu"], last["frames"] = time.process_time(), trainer.frames
            return out

        trainer._update = timed_update
        cpu0 = time.process_time()
        result = trainer.train()
        return result["fps"], last["frames"] / (last["cpu"] - cpu0), result["frames"], result["updates"]


# ---------------------------------------------------------------------------- one pipeline
def measure_pipeline(pipeline: str, args) -> dict:
    """``{"us": {clock: {variant: {row: us per agent step}}}, ...}`` (clock: ``"cpu"`` / ``"wall"``),
    the real run's rates and the settings."""
    tmp = tempfile.TemporaryDirectory(prefix=f"pong_pipeline_{pipeline}_")
    trainers = {v: build_trainer(pipeline, v, args.threads, os.path.join(tmp.name, v)) for v in VARIANTS}
    log(f"{pipeline}: trainers built")
    env_cfg = trainers["after"].cfg.env
    n = env_cfg.num_envs
    venv, actions = raw_env(env_cfg)
    us = {clock: {v: {} for v in VARIANTS} for clock in CLOCKS}
    info = {v: {} for v in VARIANTS}
    outside, update, estimator = {}, {}, {}
    try:
        # each collector from its start to a real batch for the update (stepping an env outside
        # its collector first would give that batch episodes it saw only the end of)
        for v in VARIANTS:
            trainer = trainers[v]
            base = trainer.env
            while hasattr(base, "base_env"):
                base = base.base_env
            info[v].update(
                env=type(base).__name__,
                precision=str(trainer.precision).removeprefix("torch."),
                policy=type(trainer.collection_policy).__name__,
            )
            outside[v], batch, info[v]["batches"] = first_batches(trainer, args.seconds)
            log(f"{pipeline} {v}: collector's first {info[v]['batches']} batch(es)")
            update[v] = update_time(trainer, batch, v, args.seconds)
            if trainer.minibatches is not None:  # PPO: the estimator's part of the update
                estimator[v] = estimator_time(trainer, batch, v, args.seconds / 2)
            info[v]["batch"] = batch.numel()
            log(f"{pipeline} {v}: update measured")
        # the raw env, both TorchRL envs, both policies and both collectors' per-step loops
        # (one rollout() per round), taking turns: the collector's bookkeeping is a difference
        # of these, so they are measured under the same conditions
        chunk = args.seconds / args.rounds
        cases = {"raw": (raw_stepper(venv, actions), n, chunk)}
        for v in VARIANTS:
            cases[f"env {v}"] = (env_stepper(trainers[v].env, n), n, chunk)
            cases[f"policy {v}"] = (policy_caller(trainers[v]), n, chunk / 2)
            cases[f"rollout {v}"] = (*rollout_caller(trainers[v]), 0)
        times = interleaved(cases, args.rounds)
        log(f"{pipeline}: envs, policies and collector loops measured")
        for v in VARIANTS:
            for i, clock in enumerate(CLOCKS):
                raw, env, policy = times["raw"][i], times[f"env {v}"][i], times[f"policy {v}"][i]
                row = {
                    "raw": raw,
                    "env": env - raw,
                    "policy": policy,
                    "collector": times[f"rollout {v}"][i] - env - policy + outside[v][i],
                    "update": update[v][i],
                }
                row = {key: value * 1e6 for key, value in row.items()}
                row["total"] = sum(row.values())
                row["outside"] = outside[v][i] * 1e6  # parts, not in the total a second time
                if v in estimator:
                    row["estimator"] = estimator[v][i] * 1e6
                us[clock][v] = row
    finally:
        for trainer in trainers.values():
            trainer.collector.shutdown()
            trainer.env.close()
        venv.close()
        tmp.cleanup()
    real = None
    log(f"{pipeline}: components measured")
    if args.real:
        real = dict(
            zip(
                ("wall", "cpu", "frames", "updates"),
                real_rate(pipeline, args.threads, args.real_frames or PIPELINES[pipeline]["real_frames"]),
                strict=True,
            )
        )
    return {"us": us, "info": info, "real": real}


#: (wall, CPU) order of the timing helpers' pairs
CLOCKS = ("wall", "cpu")
ROWS = (
    ("raw", "raw native env, random actions (the limit)"),
    ("env", "env overhead (TorchRL env - raw)"),
    ("policy", "policy forward on the collector's batch"),
    ("collector", "collector bookkeeping"),
    ("outside", "  of which per batch (clone, episode assembly)"),
    ("update", "update (per agent step of its batch)"),
    ("estimator", "  of which the value estimator"),
    ("total", "total"),
)


def report(pipeline: str, result: dict) -> str:
    us, info, real = result["us"], result["info"], result["real"]
    b, a = info["before"], info["after"]
    ppo = pipeline == "ppo"
    lines = [
        PIPELINES[pipeline]["title"],
        f"  before: {b['env']} path, {b['precision']}"
        + (", trunk twice per loss step, critic on every next state" if ppo else "")
        + f"; collector policy {b['policy']}; update batch {b['batch']} steps",
        f"  after:  {a['env']}, {a['precision']}"
        + (", trunk once per loss step, next states reused" if ppo else "")
        + f"; collector policy {a['policy']}; update batch {a['batch']} steps",
        f"  {'':<46} {'CPU time, us per agent step':>35}   {'wall clock':>17}",
        f"  {'':<46} {'before':>10} {'after':>10} {'after/before':>13}   {'before':>8} {'after':>8}",
    ]
    for key, label in ROWS:
        if key not in us["cpu"]["before"]:
            continue
        x, y = us["cpu"]["before"][key], us["cpu"]["after"][key]
        ratio = f"{y / x:>13.2f}" if x > 1e-3 else f"{'':>13}"
        lines.append(
            f"  {label:<46} {x:>10.1f} {y:>10.1f} {ratio}   {us['wall']['before'][key]:>8.1f} {us['wall']['after'][key]:>8.1f}"
        )

    def rates(clock):
        return {v: (1e6 / us[clock][v]["total"], 1e6 / us[clock][v]["raw"]) for v in VARIANTS}

    cpu, wall = rates("cpu"), rates("wall")
    lines.append(
        f"  {'end-to-end rate implied (agent steps/s)':<46} {cpu['before'][0]:>10.0f} {cpu['after'][0]:>10.0f} "
        f"{cpu['after'][0] / cpu['before'][0]:>13.2f}   {wall['before'][0]:>8.0f} {wall['after'][0]:>8.0f}"
    )
    lines.append(
        f"  {'  / raw env rate':<46} {cpu['before'][0] / cpu['before'][1]:>10.2f} {cpu['after'][0] / cpu['after'][1]:>10.2f} "
        f"{'':>13}   {wall['before'][0] / wall['before'][1]:>8.2f} {wall['after'][0] / wall['after'][1]:>8.2f}"
    )
    if real is not None:
        lines.append(
            f"  {'real OnPolicyTrainer.train() (agent steps/s)':<46} {'-':>10} {real['cpu']:>10.0f} {'':>13}   {'-':>8} {real['wall']:>8.0f}"
        )
        lines.append(
            f"  {'  / raw env rate':<46} {'-':>10} {real['cpu'] / cpu['after'][1]:>10.2f} {'':>13}   {'-':>8} {real['wall'] / wall['after'][1]:>8.2f}"
        )
        lines.append(f"  (real run: {real['frames']} agent steps, {real['updates']} updates)")
    if pipeline == "reinforce":
        lines.append("  goal: end-to-end / raw env rate >= 0.6")
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pipelines", nargs="+", choices=tuple(PIPELINES), default=list(PIPELINES))
    parser.add_argument("--seconds", type=float, default=4.0, help="seconds per measurement (the env's: 1.5x)")
    parser.add_argument(
        "--rounds", type=int, default=5, help="rounds of the interleaved env, policy and collector-loop measurements (median)"
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads (0: torch's default); ALE threads: the native env's auto"
    )
    parser.add_argument(
        "--real-frames", type=int, default=0, help="agent steps of the real trainer run (0: per pipeline, see PIPELINES)"
    )
    parser.add_argument("--no-real", dest="real", action="store_false", help="skip the real OnPolicyTrainer run")
    args = parser.parse_args(argv)
    global _START
    _START = Clock()
    warnings.filterwarnings("ignore")
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_line(), flush=True)
    print(f"native ALE threads: auto = min(cores, num_envs), --seconds {args.seconds}", flush=True)
    for pipeline in args.pipelines:
        clock = Clock()
        result = measure_pipeline(pipeline, args)
        wall, cpu = clock.elapsed()
        # a CPU share well below 1 per usable core: other processes ran on these cores meanwhile
        print(
            "\n" + report(pipeline, result) + f"\n  ({wall:.0f} s wall, {cpu:.0f} s CPU: {cpu / wall:.2f} of a core)", flush=True
        )


if __name__ == "__main__":
    main()
