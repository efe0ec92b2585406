"""A diagnostics run: validate, build the snapshots, diagnose each, write the outputs."""

from __future__ import annotations

import time
from pathlib import Path

from omegaconf import DictConfig

from pg_modules.app.config.validation import validate
from pg_modules.app.diagnostics.measure import diagnose
from pg_modules.app.diagnostics.outputs import OUT_NAME, markdown_table, plot, settings_text, snapshot_text, write_csv
from pg_modules.app.diagnostics.schema import DIAGNOSTICS
from pg_modules.app.diagnostics.snapshots import fresh_snapshot, load_snapshot, read_snapshot, snapshot_env
from pg_modules.app.trainers.base import resolve_device_and_threads

__all__ = ["run"]


def _fmt(x) -> str:
    return "?" if x is None else f"{x:.1f}"


def run(cfg: DictConfig, out_dir: str | Path, log=print) -> dict:
    """Validate ``cfg``, diagnose its snapshots and write the outputs to ``out_dir``.

    Args:
        cfg: a composed ``conf/diagnostics.yaml`` config.
        out_dir: the folder of ``gradient_variance.md``, ``.csv`` and ``.png``.
        log: prints the progress lines and the tables.

    Returns:
        ``{snapshot name: diagnose() result}``; a bad value raises
        :class:`~pg_modules.app.config.fields.ConfigError` before anything is built.
    """
    validate(cfg, extra=(DIAGNOSTICS,))
    saved = read_snapshot(cfg)
    d = cfg.diagnostics

    resolve_device_and_threads(cfg)  # threads
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    snapshots = []  # (name, actor, critic, env)
    if d.fresh:
        actor, env = fresh_snapshot(cfg)
        snapshots.append((f"fresh policy (seed {cfg.seed:d})", actor, None, env))
    if saved is not None:
        env = snapshot_env(cfg, cfg.seed, saved.get("normalization"))
        actor, critic = load_snapshot(saved, env, where=f"diagnostics.checkpoint = {d.checkpoint!r}")
        name = f"checkpoint ({saved.get('frames', '?')} frames, eval {_fmt(saved.get('last_eval'))})"
        snapshots.append((name, actor, critic if d.critic == "checkpoint" else None, env))

    results = {}
    for k, (name, actor, critic, env) in enumerate(snapshots):
        log(f"[diagnostics] {name}")
        results[name] = diagnose(cfg, actor, env, critic=critic, seed=cfg.seed + 1_000 * (k + 1), log=log)
        env.close()
    elapsed = time.perf_counter() - start

    text = settings_text(cfg, d.checkpoint, elapsed) + "\n".join(snapshot_text(name, r) for name, r in results.items())
    (out_dir / f"{OUT_NAME}.md").write_text(text)
    write_csv(out_dir / f"{OUT_NAME}.csv", results)
    plot(out_dir / f"{OUT_NAME}.png", results, f"Policy-gradient estimators on {cfg.env.id}: variance and bias")
    for name, result in results.items():
        log(f"\n{name}\n{markdown_table(result)}")
    log(f"\n[diagnostics] {elapsed:.1f} s; wrote {OUT_NAME}.md, .csv, .png to {out_dir}")
    return results
