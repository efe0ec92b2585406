"""Train a policy-gradient agent: ``python train.py [algo=reinforce|a2c|ppo|ddpg|...] [env=cartpole|pong|...] [key=value ...]``.

The on-policy algorithms train in :class:`~pg_modules.trainers.OnPolicyTrainer`, ``algo=ddpg``
in :class:`~pg_modules.trainers.OffPolicyTrainer`. Every hyperparameter is in ``conf/`` (see
``python train.py --cfg job``); each run
writes its config, CSV logs, learning curve and checkpoint to its run folder
(``outputs/<date>/<time>_<algo>_<env>``; ``-m`` sweeps go to ``multirun/``).
"""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pg_modules.config import ConfigError, validate

log = logging.getLogger("pg_modules")


@hydra.main(config_path="conf", config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    try:
        validate(cfg)
    except ConfigError as error:
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)
    logging.getLogger("torchrl").setLevel(logging.WARNING)

    from pg_modules.trainers import NonFiniteLossError, ResumeError, trainer_class

    run_dir = HydraConfig.get().runtime.output_dir
    try:
        trainer = trainer_class(cfg.algo.name)(cfg, run_dir)
    except ResumeError as error:
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)
    try:
        result = trainer.train()
    except NonFiniteLossError as error:
        print(f"training stopped: {error}", file=sys.stderr)
        sys.exit(1)
    log.info(
        "done: %d frames, %d updates, eval reward %s, running reward %s, %.0f frames/s; run folder %s",
        result["frames"],
        result["updates"],
        result["eval_reward"],
        result["running_reward"],
        result["fps"],
        run_dir,
    )
    return result["eval_reward"]


if __name__ == "__main__":
    main()
