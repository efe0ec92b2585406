"""The run's logger: TorchRL's CSV logger in the run folder, a progress bar, and optionally
TensorBoard or wandb beside the CSV files.

Example:
    >>> logger_requirement("csv") is None
    True
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import cast

from torchrl.record.loggers import CSVLogger
from tqdm.auto import tqdm

from pg_modules.app.plots import plot_run
from pg_modules.app.run_folder import LOGS_FOLDER
from pg_modules.utils import missing_package

__all__ = ["LOGGER_BACKENDS", "LOGGER_PACKAGES", "WANDB_MODES", "logger_requirement", "RunLogger"]

#: ``logger.name`` values: the CSV files are always written, the others log beside them
LOGGER_BACKENDS = ("csv", "tensorboard", "wandb")
#: what to ``pip install`` for each optional backend (the module it imports has the same name)
LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
#: ``logger.mode`` values of the wandb backend
WANDB_MODES = ("offline", "online")


def logger_requirement(backend: str) -> str | None:
    """Says whether logger ``backend`` can run here.

    Args:
        backend: one of :data:`LOGGER_BACKENDS`.

    Returns:
        ``None`` when it can, else a one-line hint naming the package to ``pip install`` (the
        import of ``tensorboard`` or ``wandb`` failed).

    Example:
        >>> logger_requirement("csv") is None
        True
    """
    package = LOGGER_PACKAGES.get(backend)
    return None if package is None else missing_package(f"the {backend} logger", package, install=f"pip install {package}")


class RunLogger:
    """TorchRL's CSV logger in the run folder, a tqdm progress bar, a learning-curve plot, and
    optionally TorchRL's TensorBoard or (offline) wandb logger beside the CSV files.

    Args:
        run_dir: the run folder.
        total_frames: the progress bar's total.
        initial_frames: where the progress bar starts (a resume's frames).
        progress_bar: whether to show the progress bar.
        backend: one of :data:`LOGGER_BACKENDS`.
        project: the wandb project.
        wandb_mode: one of :data:`WANDB_MODES`.
        run_name: the wandb run's name (default: the run folder's name).
        config: the run's config, for TensorBoard (a text entry) and wandb.

    Scalars land in ``<run_dir>/logs/scalars/<name>.csv`` (``step,value`` rows, step =
    env frames) whatever the ``backend``; :meth:`plot` draws ``<run_dir>/learning_curve.png``
    from them. ``backend``:

    * ``"csv"``: nothing else;
    * ``"tensorboard"``: :class:`~torchrl.record.loggers.TensorboardLogger` event files in
      ``<run_dir>/tensorboard/`` (each scalar at step = env frames; ``config`` as a text entry);
    * ``"wandb"``: :class:`~torchrl.record.loggers.WandbLogger`, one history row per
      :meth:`log` call (``train/step`` / ``eval/step`` = env frames), files in
      ``<run_dir>/wandb/``. ``wandb_mode="offline"`` (default) needs no account and no network
      (``wandb sync <run_dir>/wandb/offline-run-*`` uploads it later); the run id is kept in
      ``<run_dir>/wandb/run_id``, so a resumed run continues the same wandb run.

    Example:
        >>> import tempfile
        >>> run_dir = tempfile.mkdtemp()
        >>> logger = RunLogger(run_dir, total_frames=100, progress_bar=False)
        >>> logger.log({"train/loss": 0.5}, frames=10)
        >>> logger.close()
        >>> (Path(run_dir) / "logs" / "scalars" / "train" / "loss.csv").read_text().split()
        ['10,0.5']
    """

    def __init__(
        self,
        run_dir: str | Path,
        total_frames: int,
        initial_frames: int = 0,
        progress_bar: bool = True,
        backend: str = "csv",
        *,
        project: str = "pg_modules",
        wandb_mode: str = "offline",
        run_name: str | None = None,
        config: dict | None = None,
    ):
        if backend not in LOGGER_BACKENDS:
            raise ValueError(f"logger backend must be one of {', '.join(LOGGER_BACKENDS)}, got {backend!r}")
        hint = logger_requirement(backend)
        if hint is not None:
            raise ImportError(hint)
        self.run_dir = Path(run_dir)
        self.backend = backend
        self.csv = CSVLogger(exp_name=LOGS_FOLDER, log_dir=str(self.run_dir))
        self.extra = None  # the TensorBoard or wandb logger
        run_name = run_name or self.run_dir.name
        if backend == "tensorboard":
            from torchrl.record.loggers import TensorboardLogger

            self.extra = TensorboardLogger(exp_name="tensorboard", log_dir=str(self.run_dir))
            if config is not None:
                self.extra.experiment.add_text("config", f"```\n{_yaml(config)}\n```", global_step=initial_frames)
        elif backend == "wandb":
            self.extra = _wandb_logger(self.run_dir, run_name, project, wandb_mode, config)
        self.bar = tqdm(
            total=total_frames,
            initial=initial_frames,
            unit="frames",
            unit_scale=True,
            dynamic_ncols=True,
            disable=not progress_bar,
        )
        self.postfix: dict[str, str] = {}

    @classmethod
    def from_config(cls, cfg, run_dir: str | Path, initial_frames: int = 0) -> RunLogger:
        """The logger of a run config: ``logger.name`` (``csv`` where absent), ``logger.project``,
        ``logger.mode``, ``logger.progress_bar``; the whole config goes to TensorBoard / wandb."""
        from omegaconf import OmegaConf

        logger_cfg = cfg.logger
        backend = logger_cfg.get("name", "csv") or "csv"
        config = cast(dict, OmegaConf.to_container(cfg, resolve=True)) if backend != "csv" else None  # a DictConfig's: a dict
        return cls(
            run_dir,
            cfg.total_frames,
            initial_frames,
            progress_bar=logger_cfg.progress_bar,
            backend=backend,
            project=logger_cfg.get("project", "pg_modules"),
            wandb_mode=logger_cfg.get("mode", "offline"),
            config=config,
        )

    def log(self, metrics: dict[str, float], frames: int) -> None:
        metrics = {name: float(value) for name, value in metrics.items()}
        for name, value in metrics.items():
            self.csv.log_scalar(name, value, step=frames)
        if self.extra is not None:
            self.extra.log_metrics(metrics, step=frames)

    def log_video(self, path: str | Path, frames: int) -> None:
        """An evaluation video written to ``path`` (mp4): the wandb backend adds it to the run
        (``eval/video``, a copy of the file); CSV and TensorBoard keep only the file."""
        if self.backend == "wandb":
            import wandb

            assert self.extra is not None  # the wandb logger, until close()
            self.extra.experiment.log({"eval/video": wandb.Video(str(path), format="mp4"), "eval/step": frames})

    def progress(self, frames: int, **postfix: float | None) -> None:
        self.bar.update(frames - self.bar.n)
        self.postfix.update({name: f"{value:.4g}" for name, value in postfix.items() if value is not None})
        self.bar.set_postfix(self.postfix, refresh=False)

    def write(self, message: str) -> None:
        self.bar.write(message)

    def plot(self, title: str = "") -> Path | None:
        return plot_run(self.run_dir, title=title)

    def close(self) -> None:
        self.bar.close()
        if self.backend == "tensorboard":
            assert self.extra is not None  # the TensorBoard logger, until close()
            self.extra.experiment.close()
        elif self.backend == "wandb":
            import wandb

            assert self.extra is not None  # the wandb logger, until close()
            self.extra.experiment.finish()
            if wandb.run is None:  # no other run in this process: stop wandb's service, which closes the run's files
                wandb.teardown()
        self.extra = None


def _yaml(config: dict) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(config))


def _wandb_logger(run_dir: Path, run_name: str, project: str, mode: str, config: dict | None):
    """TorchRL's :class:`~torchrl.record.loggers.WandbLogger` in ``<run_dir>/wandb/``: quiet (no
    console capture, no system-metrics sampling), the run id kept in ``<run_dir>/wandb/run_id``
    (a resume continues the run); ``WANDB_MODE`` is left as it was (TorchRL sets it for offline)."""
    if mode not in WANDB_MODES:
        raise ValueError(f"wandb mode must be one of {', '.join(WANDB_MODES)}, got {mode!r}")
    import wandb
    from torchrl.record.loggers import WandbLogger

    folder = run_dir / "wandb"
    folder.mkdir(parents=True, exist_ok=True)
    id_file = folder / "run_id"
    run_id = id_file.read_text().strip() if id_file.exists() else uuid.uuid4().hex[:12]
    id_file.write_text(run_id + "\n")
    settings = wandb.Settings(console="off", silent=True, x_disable_stats=True, x_disable_machine_info=True, disable_git=True)
    previous = os.environ.get("WANDB_MODE")
    try:
        return WandbLogger(
            exp_name=run_name,
            offline=mode == "offline",
            save_dir=str(run_dir),
            id=run_id,
            project=project,
            log_env_packages=False,
            mode=mode,
            config=config,
            settings=settings,
        )
    finally:
        if previous is None:
            os.environ.pop("WANDB_MODE", None)
        else:
            os.environ["WANDB_MODE"] = previous
