"""``python -m pg_modules.app.diagnostics [overrides]``: Hydra composes ``conf/diagnostics.yaml``.

A bad ``diagnostics`` value stops before anything is built, with one line on stderr naming the
field, exit status 2.
"""

from __future__ import annotations

import logging
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from pg_modules.app.config import CONF_DIR
from pg_modules.app.config.fields import ConfigError
from pg_modules.app.diagnostics.runner import run

__all__ = ["main"]


@hydra.main(config_path=str(CONF_DIR), config_name="diagnostics", version_base=None)
def _main(cfg: DictConfig) -> None:
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    out = cfg.diagnostics.out or HydraConfig.get().runtime.output_dir
    try:
        run(cfg, out)
    except ConfigError as error:
        print(f"config error: {error}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    """Run the diagnostics on the command line's overrides (Hydra reads ``sys.argv``)."""
    _main()


if __name__ == "__main__":
    main()
