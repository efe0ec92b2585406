"""Train a policy-gradient agent: ``python -m pg_modules.train [algo=reinforce|a2c|ppo|ddpg|...] [env=cartpole|pong|...] [key=value ...]``
(``python train.py ...`` in a checkout is the same entry).

The on-policy algorithms train in :class:`~pg_modules.trainers.OnPolicyTrainer`, ``algo=ddpg``
in :class:`~pg_modules.trainers.OffPolicyTrainer`. Every hyperparameter is in ``conf/`` (shipped inside the
wheel as :mod:`pg_modules.conf`; see ``python -m pg_modules.train --cfg job``); each run
writes its config, CSV logs, learning curve and checkpoint to its run folder
(``outputs/<date>/<time>_<algo>_<env>``; ``-m`` sweeps go to ``multirun/``); ``resume=<run folder>``
goes on in that folder (``conf/config.yaml``'s ``hydra.run.dir``), its logs cut back to the checkpoint.

SIGINT (Ctrl-C) and SIGTERM end the current batch, write a checkpoint and exit with one line and
128 + the signal's number (130, 143); a second signal stops at once (the last checkpoint stays).
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

try:  # Ctrl-C during the imports: one line, not an import traceback
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import DictConfig, OmegaConf

    from pg_modules.config import CONF_DIR, ConfigError, validate
    from pg_modules.sweeps import STATUS_FILE, pin_job_cores, read_status, record_job, release_job_cores, write_status
except KeyboardInterrupt:
    print("interrupted before training started: nothing saved", file=sys.stderr)
    sys.exit(130)

log = logging.getLogger("pg_modules")


def _resume_dir(resume, default: str) -> str:
    """``hydra.run.dir``'s ``resume_dir`` resolver: the resumed run's folder, else ``default``
    (:func:`pg_modules.trainers.common.resume_run_dir`; torch is imported only on a resume)."""
    if resume is None:
        return default
    from pg_modules.trainers.common import resume_run_dir

    return resume_run_dir(resume, default)


if not OmegaConf.has_resolver("resume_dir"):
    OmegaConf.register_new_resolver("resume_dir", _resume_dir)


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """One run; in a sweep (``-m``) a failed run is recorded (``status.json``, the sweep's
    ``sweep_summary.csv``) and returns NaN so that the other jobs go on."""
    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    in_sweep = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        result = run(cfg, run_dir, hydra_cfg if in_sweep else None)
    except Interrupted as error:  # SIGINT / SIGTERM: one line, no traceback; a sweep stops too
        print(error, file=sys.stderr)
        write_status(run_dir, "interrupted", error=str(error), exit_code=error.exit_code)
        sys.exit(error.exit_code)
    except RunFailed as error:
        print(error, file=sys.stderr)
        refused = error.exit_code == 2 and read_status(run_dir) is not None  # a run already in this folder
        if refused:  # its record stays its own: .hydra as it was, status.json untouched
            from pg_modules.trainers.common import restore_hydra_files

            restore_hydra_files(run_dir)
        else:
            write_status(run_dir, "failed", error=str(error), exit_code=error.exit_code)
        record_job("failed", error=str(error), exit_code=error.exit_code)  # the sweep summary's row
        if in_sweep:
            return math.nan
        sys.exit(error.exit_code)
    except Exception as error:
        write_status(run_dir, "failed", error=f"{type(error).__name__}: {error}", exit_code=1)
        record_job("failed", error=f"{type(error).__name__}: {error}", exit_code=1)
        if not in_sweep:
            raise
        log.exception("job failed")  # the traceback goes to the job's own log
        return math.nan
    finally:
        release_job_cores()
    write_status(run_dir, "completed", result=result["eval_reward"])
    record_job("completed", result=result["eval_reward"])
    return result["eval_reward"]


class RunFailed(RuntimeError):
    """A run that ended with one clear line (a bad config, a resume that cannot go on, a
    non-finite loss) and the exit code of a single run: 2 for bad input, 1 for training."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class Interrupted(RunFailed):
    """SIGINT or SIGTERM ended the run after a checkpoint was written (exit 128 + the signal)."""


def run(cfg: DictConfig, run_dir: str, sweep_hydra_cfg=None) -> dict:
    try:
        validate(cfg)
    except ConfigError as error:
        raise RunFailed(f"config error: {error}", 2) from None
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    if sweep_hydra_cfg is not None:
        cores = pin_job_cores(sweep_hydra_cfg)
        if cores is not None:
            log.info("job %s pinned to cores %s", sweep_hydra_cfg.job.num, cores)

    try:
        from pg_modules.trainers import NonFiniteLossError, ResumeError, trainer_class
        from pg_modules.trainers.common import TrainingInterrupted

        try:
            trainer = trainer_class(cfg.algo.name)(cfg, run_dir)
        except ResumeError as error:
            raise RunFailed(f"config error: {error}", 2) from None
        if cfg.resume:  # the run goes on (in this folder, by default): no longer completed, failed or interrupted
            (Path(run_dir) / STATUS_FILE).unlink(missing_ok=True)
        try:
            result = trainer.train()
        except NonFiniteLossError as error:
            raise RunFailed(f"training stopped: {error}", 1) from None
        except TrainingInterrupted as error:
            raise Interrupted(str(error), error.exit_code) from None
    except KeyboardInterrupt as error:  # Ctrl-C before training started (or a second signal): the last checkpoint stays
        signum = error.args[0] if error.args and isinstance(error.args[0], int) else 2  # a plain Ctrl-C: SIGINT
        raise Interrupted(
            f"interrupted at once: nothing saved; the last checkpoint in {run_dir}, if any, stays", 128 + signum
        ) from None
    log.info(
        "done: %d frames, %d updates, eval reward %s, running reward %s, %.0f frames/s; run folder %s",
        result["frames"],
        result["updates"],
        result["eval_reward"],
        result["running_reward"],
        result["fps"],
        run_dir,
    )
    return result


def cli() -> None:
    """``python -m pg_modules.train`` and ``python train.py``: :func:`main` with one-line errors."""
    try:
        # an unknown key or option, or a malformed override: one line and exit 2 (Hydra's own
        # message spans several lines and exits 1)
        from pg_modules.config import override_error

        line = override_error(sys.argv[1:], CONF_DIR)
        if line is not None:
            print(line, file=sys.stderr)
            sys.exit(2)
        main()
    except KeyboardInterrupt:  # Ctrl-C while Hydra starts (before the run's own handling)
        print("interrupted before training started: nothing saved", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    cli()
