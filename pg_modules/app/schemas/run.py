"""Schemas of the keys the trainers read: the top level (``seed``, ``device``, ``threads``,
``precision``, ``total_frames``), ``eval``, ``checkpoint``, ``collector`` (per ``collector.kind``),
``logger`` (per ``logger.name``), ``optim`` (per ``optim.name``) and ``resume``, in the schema language of
:mod:`pg_modules.app.config.fields` (:func:`pg_modules.app.config.validation.validate` walks them).

``resume=`` is checked here to the end, before any env is built: the path holds a checkpoint,
the file is one that ``torch.load`` reads (not a text file, not truncated or empty), it is a
train.py checkpoint, and it was trained with this run's algo, env, network, head and optimizer.

Example:
    >>> from omegaconf import OmegaConf
    >>> from pg_modules.app.config import ConfigError
    >>> try:
    ...     OPTIM.check(OmegaConf.create({"optim": {"name": "rmsprop", "lr": 1e-3, "alpha": 1.0, "eps": 1e-5,
    ...                                             "max_grad_norm": None, "anneal_lr": False}}))
    ... except ConfigError as error:
    ...     print(error)
    optim.alpha = 1.0: must be a number in [0.0, 1.0)
"""

from __future__ import annotations

import netrc
import os
import re
import zipfile
from pathlib import Path
from urllib.parse import urlparse

import torch

from pg_modules.app.builders.envs import GYM_BACKENDS, NORM_KEYS
from pg_modules.app.config.fields import (
    Bool,
    Choice,
    ConfigError,
    Int,
    Options,
    Real,
    Schema,
    Str,
    fail,
    get,
    per_option,
    refuse_unknown_keys,
)
from pg_modules.app.run_folder import quoted_override
from pg_modules.app.trainers.base import Trainer, steps_batch_frames
from pg_modules.app.trainers.checkpoint import find_checkpoint
from pg_modules.app.trainers.collectors import COLLECTOR_KINDS, COLLECTOR_MODES
from pg_modules.app.trainers.optim import OPTIMIZERS
from pg_modules.app.trainers.run_logger import LOGGER_BACKENDS, WANDB_MODES, logger_requirement
from pg_modules.app.video import make_video_env, video_requirement
from pg_modules.modules import PRECISIONS
from pg_modules.utils import missing_package

__all__ = [
    "RUN",
    "EVAL",
    "VIDEO",
    "CHECKPOINT",
    "COLLECTOR",
    "LOGGER",
    "OPTIM",
    "RESUME",
    "BUDGET",
    "MAX_SEED",
    "read_checkpoint",
    "check_video",
    "check_logger",
]

#: numpy's seeds (``np.random.seed``) are below 2**32
MAX_SEED = 2**32 - 1


def _device(cfg):
    device = get(cfg, "device")
    if not isinstance(device, str) or not re.fullmatch(r"auto|cpu|cuda(:\d+)?|mps", device):
        fail("device", device, "must be auto, cpu, cuda, cuda:<index> or mps")
    if device.startswith("cuda") and not torch.cuda.is_available():
        fail("device", device, "CUDA is not available on this machine: use auto or cpu")
    if device.startswith("cuda:") and int(device[5:]) >= torch.cuda.device_count():
        fail("device", device, f"this machine has {torch.cuda.device_count()} CUDA device(s)")
    if device == "mps" and not torch.backends.mps.is_available():
        fail("device", device, "MPS is not available on this machine: use auto or cpu")


#: the top-level keys of a run config: conf/config.yaml's and its groups
TOP_LEVEL_KEYS = (
    "seed",
    "device",
    "threads",
    "precision",
    "total_frames",
    "resume",
    "eval",
    "checkpoint",
    "logger",
    "collector",
    "network",
    "head",
    "optim",
    "algo",
    "env",
)
#: ``total_frames`` at most: frame counters are int64 (TorchRL's collectors)
MAX_FRAMES = 2**62


def _known_top_level(cfg):
    refuse_unknown_keys(cfg, "", TOP_LEVEL_KEYS, "is not a key of the run config")


def _threads(cfg):
    value = get(cfg, "threads")
    if value != "auto" and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
        fail("threads", value, "must be auto or an integer >= 0 (0: torch's default)")


RUN = Schema(
    "",
    (Int("seed", 0, MAX_SEED), Choice("precision", PRECISIONS), Int("total_frames", 1, MAX_FRAMES)),
    (_known_top_level, _device, _threads),
    also=("device", "threads"),
)


def _video_renders(cfg):
    """With videos on: imageio's ffmpeg plugin imports, and a gym env renders a frame."""
    if not cfg.eval.video:
        return
    hint = video_requirement()
    if hint is not None:
        fail("eval.video", True, hint)
    if get(cfg, "env.backend") in GYM_BACKENDS:  # a rendered frame, before any training
        try:
            make_video_env(cfg.env, seed=0).close()
        except RuntimeError as error:
            fail("eval.video", True, str(error))


VIDEO = Schema("eval", (Bool("video"), Int("video_episodes", 1)), (_video_renders,))


def check_video(cfg) -> None:
    """Check ``eval.video`` and ``eval.video_episodes`` (:data:`VIDEO`).

    With videos on, imageio's ffmpeg plugin imports (a one-line ``pip install`` hint otherwise)
    and a gym env renders a frame (``pygame`` for classic control, an OpenGL backend for MuJoCo).

    Args:
        cfg: a run config.

    Example:
        >>> from omegaconf import OmegaConf
        >>> try:
        ...     check_video(OmegaConf.create({"eval": {"video": "yes", "video_episodes": 1}}))
        ... except ConfigError as error:
        ...     print(error)
        eval.video = 'yes': must be true or false
    """
    VIDEO.check(cfg)


EVAL = Schema(
    "eval",
    (Int("interval_frames", 0), Int("episodes", 1), Int("max_steps", 1), Bool("stop_when_solved"), *VIDEO.fields),
    VIDEO.rules,
    strict=True,
)
CHECKPOINT = Schema("checkpoint", (Int("interval_frames", 0), Int("keep", 1, if_present=True)), strict=True)


def _workers_keep_no_normalisation(cfg):
    kind = cfg.collector.kind
    for key in NORM_KEYS:
        if cfg.env.get(key, False):
            fail(
                f"env.{key}",
                True,
                f"collector={kind} runs the envs in worker processes, where the normalisation statistics "
                "would stay (evaluation and checkpoints need them): use collector=single",
            )


def _ray_imports(cfg):
    hint = missing_package("collector=ray", "ray", install='pip install "ray[default]"')
    if hint is not None:
        raise ConfigError(hint)


def _collection_threads(cfg):
    value = get(cfg, "collector.threads")
    if value != "auto" and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
        fail("collector.threads", value, "must be auto or an integer >= 1 (torch's threads while collecting)")


_BATCH = (
    Choice("mode", COLLECTOR_MODES),
    Int("episodes_per_batch", 1),
    Int("frames_per_batch", 1),
    Int("steps_per_env", 1),
)
_MULTI = Schema("collector", (Int("workers", 1),), (_workers_keep_no_normalisation,))
COLLECTOR = Options(
    "collector",
    "kind",
    per_option(
        "collector",
        COLLECTOR_KINDS,
        {
            "multi_sync": _MULTI,
            "multi_async": _MULTI,
            "ray": Schema("collector", (*_MULTI.fields, Str("ray_address", optional=True)), (*_MULTI.rules, _ray_imports)),
        },
    ),
    common=Schema("collector", _BATCH, (_collection_threads,), also=("threads",)),
    hint=" (choose it with collector=<kind>)",
    default="single",
)


def _logger_installed(cfg):
    name = get(cfg, "logger.name")
    hint = logger_requirement(name)
    if hint is not None:
        fail("logger.name", name, hint)


def _wandb_project(cfg):
    project = get(cfg, "logger.project")
    if not isinstance(project, str) or not re.fullmatch(r"[\w.-]{1,128}", project):
        fail("logger.project", project, "must be a wandb project name (letters, digits, _ . -)")


def _wandb_key(cfg):
    """logger.mode=online needs a wandb API key: ``WANDB_API_KEY`` or ``wandb login``'s netrc entry."""
    if get(cfg, "logger.mode") != "online" or os.environ.get("WANDB_API_KEY"):
        return
    host = urlparse(os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai")).hostname
    try:
        found = netrc.netrc(os.environ.get("NETRC")).authenticators(host or "")
    except (OSError, netrc.NetrcParseError):
        found = None
    if not found:
        fail("logger.mode", "online", "needs a wandb API key: run `wandb login` or set WANDB_API_KEY, or use logger.mode=offline")


LOGGER = Options(
    "logger",
    "name",
    per_option(
        "logger",
        LOGGER_BACKENDS,
        {
            "tensorboard": Schema("logger", (), (_logger_installed,)),
            "wandb": Schema(
                "logger", (Choice("mode", WANDB_MODES),), (_wandb_project, _logger_installed, _wandb_key), also=("project",)
            ),
        },
    ),
    common=Schema("logger", (Bool("progress_bar"), Int("interval_frames", 0))),
    default="csv",
)


def check_logger(cfg) -> None:
    """Check the ``logger`` fields (:data:`LOGGER`), and that the chosen backend's package imports.

    A missing package is a one-line ``pip install`` hint; configs without ``logger.name`` log to CSV.

    Args:
        cfg: a run config.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"logger": {"name": "tb", "progress_bar": True, "interval_frames": 0}})
        >>> try:
        ...     check_logger(cfg)
        ... except ConfigError as error:
        ...     print(error)
        logger.name = 'tb': must be one of csv, tensorboard, wandb
    """
    LOGGER.check(cfg)


def _no_alpha(cfg):
    """``optim.alpha`` is RMSprop's; another optimizer's config may carry it only as null (the
    left-over of an env's RMSprop choice, as tuned/ppo_pong.yaml's)."""
    alpha = cfg.optim.get("alpha")
    if alpha is not None:
        fail("optim.alpha", alpha, f"is RMSprop's decay; optim={cfg.optim.name} does not use it: use null or optim=rmsprop")


_LR = Real("lr", 0.0, low_open=True)
_EPS = Real("eps", 0.0, low_open=True)
_COMMON_OPTIM = (
    Real("max_grad_norm", 0.0, low_open=True, optional=True),
    Bool("anneal_lr"),
    Int("anneal_frames", 1, optional=True, if_present=True),
)
OPTIM = Options(
    "optim",
    "name",
    per_option(
        "optim",
        OPTIMIZERS,
        {
            "adam": Schema("optim", (_LR, _EPS, *_COMMON_OPTIM), (_no_alpha,), also=("alpha",)),
            "rmsprop": Schema("optim", (_LR, _EPS, Real("alpha", 0.0, 1.0, high_open=True), *_COMMON_OPTIM)),
            "sgd": Schema("optim", (_LR, *_COMMON_OPTIM), (_no_alpha,), also=("alpha",)),
        },
    ),
)


def _budget_holds_a_batch(cfg):
    """collector.mode=steps: the run trains whole batches within total_frames, so at least one."""
    if cfg.collector.mode != "steps":
        return
    batch = steps_batch_frames(cfg)
    if cfg.total_frames < batch:
        fail(
            "total_frames",
            cfg.total_frames,
            f"is less than one batch, env.num_envs x collector.steps_per_env = {batch} frames: the run trains whole "
            "batches within total_frames",
        )


#: checked after the groups: the budget against the batch
BUDGET = Schema("", (), (_budget_holds_a_batch,))


def read_checkpoint(path) -> dict:
    """The checkpoint ``resume=`` names (a file, or a run folder holding ``checkpoint.pt``), read
    on the CPU; a one-line :class:`~pg_modules.app.config.fields.ConfigError` naming ``resume`` when there is
    none, the file is not a checkpoint (a text file, an empty or truncated one) or not train.py's.

    Example:
        >>> import tempfile, pathlib
        >>> notes = pathlib.Path(tempfile.mkdtemp()) / "notes.txt"
        >>> _ = notes.write_text("hello")
        >>> try:
        ...     read_checkpoint(notes)
        ... except ConfigError as error:
        ...     print(str(error).split(": ", 1)[1])
        is not a checkpoint (torch.load cannot read it: not a zip archive or a pickle)
    """
    try:
        file = find_checkpoint(path)
    except FileNotFoundError as error:
        folder = Path(str(path)).expanduser()
        if (folder / ".hydra" / "config.yaml").is_file():  # a run killed before (or while) writing its first checkpoint
            fail(
                "resume",
                path,
                f"no checkpoint in this run folder yet (the run stopped before its first save): "
                f"start it over in it with {quoted_override('hydra.run.dir', folder)}",
            )
        fail("resume", path, str(error).removeprefix("resume: "))
    where = "" if file == Path(path).expanduser() else f"its {file.name} "  # a run folder: name the file in it
    if file.stat().st_size == 0:
        fail("resume", path, f"{where}is empty (0 bytes): not a checkpoint")
    with open(file, "rb") as f:
        magic = f.read(4)
    if magic != b"PK\x03\x04" and magic[:1] != b"\x80":  # torch.save writes a zip archive (a pickle before torch 1.6)
        fail("resume", path, f"{where}is not a checkpoint (torch.load cannot read it: not a zip archive or a pickle)")
    if magic == b"PK\x03\x04" and not zipfile.is_zipfile(file):
        fail("resume", path, f"{where}is a truncated or corrupt checkpoint: its zip archive has no end (cut short while copied?)")
    try:
        # a zip archive is memory-mapped: the weights are not read (the trainer loads them again)
        state = torch.load(file, map_location="cpu", weights_only=False, mmap=magic == b"PK\x03\x04")
    except Exception as error:  # noqa: BLE001 - corrupt archives (RuntimeError), bad pickles, EOF: all unreadable
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        fail("resume", path, f"{where}cannot be read, a corrupt checkpoint? (torch.load: {first})")
    if not isinstance(state, dict) or not isinstance(state.get("config"), dict):
        fail("resume", path, f"{where}is not a train.py checkpoint (no config in it)")
    return state


def _resume(cfg):
    resume = get(cfg, "resume")
    if resume is None:
        return
    state = read_checkpoint(resume)
    saved = state["config"]
    for group in Trainer.RESUME_GROUPS:
        trained = (saved.get(group) or {}).get("name")
        if trained != cfg[group]["name"]:
            fail(
                "resume",
                resume,
                f"the checkpoint was trained with {group}={trained}, this run asks for {group}={cfg[group]['name']}",
            )
    trained = state.get("precision")  # precision=auto takes the checkpoint's (pg_modules.app.trainers.base.run_precision)
    if cfg.precision != "auto" and trained is not None and trained != cfg.precision:
        fail(
            "resume",
            resume,
            f"the checkpoint's networks computed in {trained}, this run asks for precision={cfg.precision}: "
            f"resume with precision={trained} or precision=auto",
        )


RESUME = Schema("", (Str("resume", optional=True, allowed="must be a run folder, its checkpoint.pt, or null"),), (_resume,))
