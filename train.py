"""Train a policy-gradient agent: ``python train.py [algo=reinforce|a2c|ppo|ddpg|...] [env=cartpole|pong|...] [key=value ...]``.

The on-policy algorithms train in :class:`~pg_modules.trainers.OnPolicyTrainer`, ``algo=ddpg``
in :class:`~pg_modules.trainers.OffPolicyTrainer`. Every hyperparameter is in ``conf/`` (see
``python train.py --cfg job``); each run
writes its config, CSV logs, learning curve and checkpoint to its run folder
(``outputs/<date>/<time>_<algo>_<env>``; ``-m`` sweeps go to ``multirun/``).
"""

from __future__ import annotations

import logging
import math
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from pg_modules.config import ConfigError, validate
from pg_modules.sweeps import pin_job_cores, read_status, release_job_cores, write_status

log = logging.getLogger("pg_modules")


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """One run; in a sweep (``-m``) a failed run is recorded (``status.json``, the sweep's
    ``sweep_summary.csv``) and returns NaN so that the other jobs go on."""
    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    in_sweep = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        result = run(cfg, run_dir, hydra_cfg if in_sweep else None)
    except RunFailed as error:
        print(error, file=sys.stderr)
        if in_sweep or read_status(run_dir) is None:  # never overwrite the record of a run already in this folder
            write_status(run_dir, "failed", error=str(error), exit_code=error.exit_code)
        if in_sweep:
            return math.nan
        sys.exit(error.exit_code)
    except Exception as error:
        write_status(run_dir, "failed", error=f"{type(error).__name__}: {error}", exit_code=1)
        if not in_sweep:
            raise
        log.exception("job failed")  # the traceback goes to the job's own log
        return math.nan
    finally:
        release_job_cores()
    write_status(run_dir, "completed", result=result["eval_reward"])
    return result["eval_reward"]


class RunFailed(RuntimeError):
    """A run that ended with one clear line (a bad config, a resume that cannot go on, a
    non-finite loss) and the exit code of a single run: 2 for bad input, 1 for training."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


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

    from pg_modules.trainers import NonFiniteLossError, ResumeError, trainer_class

    try:
        trainer = trainer_class(cfg.algo.name)(cfg, run_dir)
    except ResumeError as error:
        raise RunFailed(f"config error: {error}", 2) from None
    try:
        result = trainer.train()
    except NonFiniteLossError as error:
        raise RunFailed(f"training stopped: {error}", 1) from None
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


if __name__ == "__main__":
    main()
