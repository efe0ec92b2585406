"""Helpers every trainer uses: device, optimizer, logging, evaluation, checkpoint files (the
trainer skeleton itself is :class:`pg_modules.app.trainers.base.Trainer`).

Example:
    >>> resolve_device("cpu")
    device(type='cpu')
"""

from __future__ import annotations

import glob
import io
import math
import os
import random
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import cast

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.record.loggers import CSVLogger
from tqdm.auto import tqdm

from pg_modules.app.run_folder import resume_override
from pg_modules.utils import atomic_write_text, fsync_path, missing_package

__all__ = [
    "OPTIMIZERS",
    "NonFiniteLossError",
    "ResumeError",
    "TrainingInterrupted",
    "resolve_device",
    "make_optimizer",
    "flatten_parameters",
    "flat_optimizer_state",
    "clip_grad_norm",
    "evaluate",
    "RunLogger",
    "LOGGER_BACKENDS",
    "logger_requirement",
    "save_checkpoint",
    "load_checkpoint",
    "find_checkpoint",
    "checkpoint_files",
    "cut_logs",
    "resume_run_dir",
    "rng_state",
    "set_rng_state",
    "plot_run",
]

OPTIMIZERS = ("adam", "rmsprop", "sgd")
CHECKPOINT_NAME = "checkpoint.pt"
LOG_NAME = "logs"


class NonFiniteLossError(RuntimeError):
    """A loss, gradient or parameter came out NaN or infinite; nothing of that step is saved and
    the last checkpoint is kept."""


class TrainingInterrupted(RuntimeError):
    """SIGINT or SIGTERM stopped training at the end of a batch, after a checkpoint was written.

    ``exit_code``: 128 + the signal's number (130 for SIGINT, 143 for SIGTERM), the shell's
    convention for a process ended by a signal."""

    def __init__(self, signum: int, frames: int, run_dir: str | Path):
        import signal

        self.signum, self.frames, self.run_dir = signum, frames, Path(run_dir)
        self.exit_code = 128 + signum
        super().__init__(
            f"{signal.Signals(signum).name}: interrupted at frame {frames}: checkpoint saved in {self.run_dir}; "
            f"{resume_override(self.run_dir)} continues"
        )


class ResumeError(ValueError):
    """``resume=`` names a checkpoint that this run's config cannot continue."""


def resolve_device(name: str) -> torch.device:
    """``"auto"`` means CUDA when present, else CPU; anything else is passed to ``torch.device``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_optimizer(cfg, params, *, fused: bool = False) -> torch.optim.Optimizer:
    """Optimizer from an ``optim`` config: ``adam`` (lr, eps), ``rmsprop`` (lr, alpha = decay, eps), ``sgd`` (lr).

    ``params``: parameters, or parameter groups (dicts, each may set its own ``lr``).
    ``fused``: PyTorch's fused kernel where the optimizer has one (Adam, SGD; on the CPU too),
    else the multi-tensor ``foreach`` one.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"name": "rmsprop", "lr": 1e-4, "alpha": 0.99, "eps": 1e-5})
        >>> make_optimizer(cfg, [torch.nn.Parameter(torch.zeros(1))]).defaults["alpha"]
        0.99
    """
    params = list(params)
    tensors = sum(len(group["params"]) if isinstance(group, dict) else 1 for group in params)
    # foreach: one kernel per step for all parameters (PyTorch picks it only on CUDA by itself),
    # but a single (flat, see flatten_parameters) tensor is cheapest on the plain path (~-35%);
    # fused: one kernel for the whole update (the off-policy trainer's many small steps);
    # None leaves PyTorch's default
    foreach = tensors > 1
    kernel_foreach, kernel_fused = (None, True) if fused else (foreach, None)
    optimizer: torch.optim.Optimizer
    if cfg.name == "adam":
        optimizer = torch.optim.Adam(params, lr=cfg.lr, eps=cfg.eps, foreach=kernel_foreach, fused=kernel_fused)
    elif cfg.name == "rmsprop":
        return torch.optim.RMSprop(params, lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps, foreach=foreach)
    elif cfg.name == "sgd":
        optimizer = torch.optim.SGD(params, lr=cfg.lr, foreach=kernel_foreach, fused=kernel_fused)
    else:
        raise ValueError(f"optim.name must be one of {OPTIMIZERS}, got {cfg.name!r}")
    if fused:
        optimizer.register_step_post_hook(_count_fused_step)
    return optimizer


def _count_fused_step(optimizer, args, kwargs) -> None:
    """A fused step writes the parameters in place without bumping their version counters
    (torch 2.13; the plain and foreach kernels do): bump them, or whatever is keyed on versions
    (the bf16 weight copy of :class:`~pg_modules.modules.precision.LowPrecision`, autograd's
    saved-tensor checks) would take the parameters for unchanged."""
    torch.autograd.graph.increment_version([p for group in optimizer.param_groups for p in group["params"]])


def flatten_parameters(params) -> torch.nn.Parameter | None:
    """Moves ``params`` into one contiguous flat parameter, and their gradients into its ``.grad``.

    Every parameter's ``.data`` and ``.grad`` become views into the returned parameter and its
    gradient (the modules keep their own parameters: state dicts, hooks and functional losses
    see nothing else), so an optimizer and gradient clipping given ``[flat]`` do one tensor
    operation where they did one per parameter: on CartPole A2C's 12 small tensors, the RMSprop
    step, clipping and ``zero_grad`` take ~75 instead of ~270 us per update. The arithmetic is
    elementwise, so the steps are those of the per-parameter optimizer (the clipping norm up to
    float rounding), with one difference: a parameter that gets no gradient in a backward pass
    sees a zero one (it is not skipped; Adam's momentum still moves it).

    The gradients must be zeroed in place (``flat.grad.zero_()``), never set to ``None``.
    ``None`` (nothing done) when fewer than two parameters require grad, or when they do not
    share a dtype and a device.

    Example:
        >>> net = torch.nn.Linear(3, 2)
        >>> flat = flatten_parameters(net.parameters())
        >>> flat.shape, net.weight.data_ptr() == flat.data_ptr()
        (torch.Size([8]), True)
        >>> net(torch.ones(1, 3)).sum().backward()
        >>> bool(torch.equal(flat.grad[-2:], torch.ones(2)))  # the bias's gradient, in place
        True
    """
    params = [p for p in params if p.requires_grad]
    if len(params) < 2 or len({(p.dtype, p.device) for p in params}) > 1:
        return None
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = torch.zeros_like(flat)
    values, grads = flat.detach(), flat.grad
    offset = 0
    for p in params:
        n = p.numel()
        # the same Python object, now a parameter over the flat storage (swap_tensors) that
        # shares its version counter: an optimizer's in-place step on the flat parameter counts
        # as a change of every parameter (autograd's checks, caches keyed on versions)
        torch.utils.swap_tensors(p, torch.nn.Parameter(values[offset : offset + n].view_as(p)))
        p.grad = grads[offset : offset + n].view_as(p)
        offset += n
    return flat


def flat_optimizer_state(state: dict, sizes: list[int]) -> dict | None:
    """An optimizer state dict saved over separate parameters of ``sizes`` elements (one group,
    in :func:`flatten_parameters`' order), laid out for their flat parameter: each per-element
    entry (Adam's moments, RMSprop's square averages) concatenated, each scalar (``step``) taken
    from the first parameter, where they agree. ``None`` when ``state`` is not such a dict. A
    resume of a checkpoint written before the parameters were flattened goes on with its
    optimizer state this way.

    Example:
        >>> saved = {"state": {0: {"square_avg": torch.ones(2, 2)}, 1: {"square_avg": torch.zeros(3)}},
        ...          "param_groups": [{"lr": 0.1, "params": [0, 1]}]}
        >>> flat = flat_optimizer_state(saved, [4, 3])
        >>> flat["state"][0]["square_avg"].tolist(), flat["param_groups"][0]["params"]
        ([1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0], [0])
    """
    groups = state.get("param_groups", [])
    if len(groups) != 1 or len(groups[0]["params"]) != len(sizes) or len(sizes) < 2:
        return None
    ids, per_param = groups[0]["params"], state.get("state", {})
    entries = [per_param.get(i, {}) for i in ids]
    flat_entry = {}
    for key in entries[0]:
        values = [entry.get(key) for entry in entries]
        if any(not isinstance(value, torch.Tensor) for value in values):
            return None
        if all(value.numel() == size for value, size in zip(values, sizes, strict=True)):
            flat_entry[key] = torch.cat([value.reshape(-1) for value in values])
        elif all(value.numel() == 1 and torch.equal(value, values[0]) for value in values):
            flat_entry[key] = values[0]
        else:
            return None
    if any(set(entry) != set(entries[0]) for entry in entries):
        return None
    return {"state": {0: flat_entry} if flat_entry else {}, "param_groups": [{**groups[0], "params": [0]}]}


@torch.no_grad()
def clip_grad_norm(params: list[torch.nn.Parameter], max_norm: float) -> torch.Tensor:
    """:func:`torch.nn.utils.clip_grad_norm_` (2-norm; returns the norm before clipping), the
    same operations written out for a single tensor (a flat parameter): ~12 instead of ~34 us
    per call on the CPU, with the same result.

    Example:
        >>> p = torch.nn.Parameter(torch.zeros(2)); p.grad = torch.tensor([3.0, 4.0])
        >>> float(clip_grad_norm([p], 1.0)), [round(g, 4) for g in p.grad.tolist()]
        (5.0, [0.6, 0.8])
    """
    if len(params) != 1 or params[0].grad is None:
        return torch.nn.utils.clip_grad_norm_(params, max_norm).detach()
    grad = params[0].grad
    norm = _vector_norm(grad.view(-1))
    if max_norm != math.inf:
        grad.mul_((max_norm / (norm + 1e-6)).clamp_(max=1.0))
    return norm


#: elements per partial norm of :func:`_vector_norm`
NORM_CHUNK = 4096


def _vector_norm(flat: torch.Tensor) -> torch.Tensor:
    """The 2-norm of a 1-d tensor: the norm of the norms of its chunks of :data:`NORM_CHUNK`
    elements when it has more than 16 of them, which keeps float32 accurate on millions of
    entries (docs/design.md, "Gradient norm of a flat parameter").

    Example:
        >>> flat = torch.full((100_000,), 0.5)
        >>> round(float(_vector_norm(flat)), 3)
        158.114
    """
    chunks = flat.numel() // NORM_CHUNK
    if chunks <= 16:
        return torch.linalg.vector_norm(flat)
    whole = chunks * NORM_CHUNK
    partial = torch.linalg.vector_norm(flat[:whole].view(chunks, NORM_CHUNK), dim=1)
    return torch.linalg.vector_norm(torch.cat([partial, torch.linalg.vector_norm(flat[whole:]).view(1)]))


@torch.no_grad()
def evaluate(env: EnvBase, policy: TensorDictModule, max_steps: int) -> torch.Tensor:
    """Deterministic-policy return of the first episode of every sub-env of ``env``.

    Sub-envs run in parallel until each has finished one episode (or ``max_steps``);
    an unfinished episode counts with the reward collected so far. Only the episode totals
    are kept, step by step (a stored rollout of long Atari games at 27k steps x 10 envs of
    84x84x4 frames would take tens of GB).
    """
    returns = finished = None
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        tensordict = env.reset()
        for _ in range(max_steps):
            tensordict, next_tensordict = env.step_and_maybe_reset(policy(tensordict))
            done = tensordict.get(("next", "done")).reshape(-1)
            total = tensordict.get(("next", "episode_reward")).reshape(-1).float()
            if returns is None:
                returns, finished = total.clone(), torch.zeros_like(done)
            assert finished is not None  # set with returns
            returns = torch.where(finished, returns, total)  # frozen at each sub-env's first episode end
            finished = finished | done
            if bool(finished.all()):
                break
            tensordict = next_tensordict
    assert returns is not None  # max_steps >= 1 (the eval schema's minimum): at least one step
    return returns


#: ``logger.name`` values: the CSV files are always written, the others log beside them
LOGGER_BACKENDS = ("csv", "tensorboard", "wandb")
#: what to ``pip install`` for each optional backend (the module it imports has the same name)
LOGGER_PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}
#: ``logger.mode`` values of the wandb backend
WANDB_MODES = ("offline", "online")


def logger_requirement(backend: str) -> str | None:
    """``None`` when logger ``backend`` can run here, else a one-line hint naming the package
    to ``pip install`` (the import of ``tensorboard`` or ``wandb`` failed).

    Example:
        >>> logger_requirement("csv") is None
        True
    """
    package = LOGGER_PACKAGES.get(backend)
    return None if package is None else missing_package(f"the {backend} logger", package, install=f"pip install {package}")


class RunLogger:
    """TorchRL's CSV logger in the run folder, a tqdm progress bar, a learning-curve plot, and
    optionally TorchRL's TensorBoard or (offline) wandb logger beside the CSV files.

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
        self.csv = CSVLogger(exp_name=LOG_NAME, log_dir=str(self.run_dir))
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


def plot_run(run_dir: str | Path, title: str = "") -> Path | None:
    """Learning curve of one run folder: training episode reward, running reward and the
    deterministic evaluation against env frames, and beside it against training wall time
    (``train/wall_time``, resumes included) when the run logged it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    curves = {
        "train/episode_reward": "train episode reward",
        "train/running_reward": "running reward (EMA 0.99)",
        "eval/reward_mean": "eval (deterministic)",
    }
    data = {name: _read_scalar(run_dir, name) for name in (*curves, "train/wall_time")}
    if all(data[name] is None for name in curves):
        return None
    clock = data["train/wall_time"]
    fig, axes = plt.subplots(1, 2 if clock is not None else 1, figsize=(12 if clock is not None else 7, 4), squeeze=False)
    for name, label in curves.items():
        curve = data[name]
        if curve is None:
            continue
        frames, values = curve[:, 0], curve[:, 1]
        style = dict(label=label, marker="o" if name.startswith("eval") else None)
        axes[0, 0].plot(frames, values, **style)
        if clock is not None:  # each value at the wall time its frame count was reached
            axes[0, 1].plot(np.interp(frames, clock[:, 0], clock[:, 1]) / 60, values, **style)
    axes[0, 0].set_xlabel("env frames")
    if clock is not None:
        axes[0, 1].set_xlabel("training wall time (minutes)")
    for ax in axes[0]:
        ax.set_ylabel("episode reward")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(title)
    out = run_dir / "learning_curve.png"
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def _read_scalar(run_dir: Path, name: str) -> np.ndarray | None:
    """``[rows, (frames, value)]`` of a logged scalar, or None when it was never logged."""
    path = run_dir / LOG_NAME / "scalars" / f"{name}.csv"
    if not path.exists() or path.stat().st_size == 0:
        return None
    return np.loadtxt(path, delimiter=",", ndmin=2)


def rng_state() -> dict:
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


#: temporary files of checkpoint writes (a write killed midway leaves one: the next save removes it)
TMP_PATTERN = ".checkpoint-*.tmp"


def checkpoint_files(run_dir: str | Path) -> list[tuple[int, Path]]:
    """The numbered checkpoints ``checkpoint-<frames>.pt`` of ``run_dir`` (``checkpoint.keep`` > 1),
    ``(frames, path)``, oldest first."""
    found = []
    for path in Path(run_dir).glob("checkpoint-*.pt"):
        frames = path.stem.removeprefix("checkpoint-")
        if frames.isdigit():
            found.append((int(frames), path))
    return sorted(found)


def save_checkpoint(state: dict, run_dir: str | Path, keep: int = 1) -> Path:
    """Write ``state`` to ``<run_dir>/checkpoint.pt`` atomically (temp file, fsync, rename).

    A crash or ``kill -9`` mid-write leaves the previous checkpoint intact; the temporary file it
    leaves (``.checkpoint-*.tmp``) is removed by the next save. With ``keep`` > 1 the checkpoint
    is written as ``checkpoint-<frames>.pt`` and ``checkpoint.pt`` is (atomically) a hard link to
    it, the newest; the ``keep`` newest numbered files are kept, and any numbered file past
    ``state["frames"]`` (a stretch that a resume from an earlier checkpoint gave up) is removed.
    With ``keep`` = 1 only ``checkpoint.pt`` remains.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    for leftover in run_dir.glob(TMP_PATTERN):  # killed writes of earlier saves
        leftover.unlink(missing_ok=True)
    path = run_dir / CHECKPOINT_NAME
    frames = int(state.get("frames", 0))
    # serialised in memory first: a full disk then fails as the OSError of a plain write
    # (torch's zip writer on a full disk raises "unexpected pos" instead)
    data = io.BytesIO()
    torch.save(state, data)
    fd, tmp = tempfile.mkstemp(dir=run_dir, prefix=".checkpoint-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.getbuffer())
            f.flush()
            os.fsync(f.fileno())
        if keep > 1:
            numbered = run_dir / f"checkpoint-{frames}.pt"
            os.replace(tmp, numbered)
            _link_over(numbered, path)
        else:
            os.replace(tmp, path)
        fsync_path(run_dir)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    checkpoints = checkpoint_files(run_dir)
    older = [p for f, p in checkpoints if f < frames]
    stale = [p for f, p in checkpoints if f > frames] + (older[: max(0, len(older) - (keep - 1))] if keep > 1 else older)
    if keep <= 1:
        stale += [p for f, p in checkpoints if f == frames]
    for old in stale:
        old.unlink(missing_ok=True)
    return path


def make_latest(checkpoint: str | Path, run_dir: str | Path) -> None:
    """Make ``run_dir/checkpoint.pt`` the resumed ``checkpoint`` (an older ``checkpoint-<frames>.pt``
    of that folder), atomically, before its logs are cut back to it: a resume that dies before
    its first save then resumes from the same point, never past logs it has cut."""
    checkpoint, latest = Path(checkpoint).resolve(), Path(run_dir).resolve() / CHECKPOINT_NAME
    if checkpoint.parent != latest.parent or checkpoint == latest or (latest.exists() and os.path.samefile(checkpoint, latest)):
        return
    _link_over(checkpoint, latest)


def _link_over(source: Path, target: Path) -> None:
    """``target`` becomes, atomically, a hard link to ``source`` (a copy where the file system
    has no hard links), through a ``.checkpoint-*.tmp`` name that a killed call leaves for the
    next save to remove."""
    link = target.with_name(f".checkpoint-{uuid.uuid4().hex[:8]}.tmp")
    try:
        try:
            os.link(source, link)
        except OSError:
            shutil.copyfile(source, link)
        os.replace(link, target)
    finally:
        if os.path.exists(link):
            os.remove(link)


def cut_logs(run_dir: str | Path, frames: int) -> int:
    """Cut every CSV under ``<run_dir>/logs/scalars`` back to its rows at ``frames`` or before (a
    resume from the checkpoint at ``frames``: the rows logged after it, up to a kill, are
    dropped and logged again by the resumed run); a torn last line (a kill mid-write) goes too.
    Each file is rewritten atomically. Evaluation videos past ``frames`` are removed. Returns
    the number of rows dropped."""
    run_dir = Path(run_dir)
    dropped = 0
    scalars = run_dir / LOG_NAME / "scalars"
    for leftover in scalars.rglob(".*.tmp") if scalars.is_dir() else ():  # a cut killed midway (atomic_write_text)
        leftover.unlink(missing_ok=True)
    for path in sorted(scalars.rglob("*.csv")) if scalars.is_dir() else ():
        text = path.read_text()
        lines = text.splitlines(keepends=True)
        kept = []
        for line in lines:
            step, sep, value = line.partition(",")
            try:
                ok = line.endswith("\n") and sep and float(step) <= frames
                float(value)
            except ValueError:
                ok = False
            if ok:
                kept.append(line)
        if len(kept) == len(lines):
            continue
        dropped += len(lines) - len(kept)
        atomic_write_text(path, "".join(kept))
    for video in (run_dir / "videos").glob("eval_*.mp4"):
        number = video.stem.removeprefix("eval_")
        if number.isdigit() and int(number) > frames:
            video.unlink(missing_ok=True)
    return dropped


_HYDRA_KEPT: dict[str, int] = {}  # run folder -> the number n of the .hydra/*.<n>.yaml copies this process kept


def resume_run_dir(resume, default: str) -> str:
    """``hydra.run.dir`` (the ``resume_dir`` resolver of ``conf/config.yaml``): the folder of
    ``resume=`` (a run folder, or a checkpoint file in one) when it holds a checkpoint, else
    ``default``. A resumed run so goes on in its own folder; before Hydra writes this
    invocation's ``.hydra/{config,hydra,overrides}.yaml`` there, the previous ones are kept as
    ``.hydra/config.<n>.yaml`` (and ``hydra.<n>``, ``overrides.<n>``), n = 1, 2, ... in order.

    Example:
        >>> resume_run_dir(None, "outputs/x")
        'outputs/x'
    """
    if resume is None or str(resume) in ("", "None", "null"):
        return default
    import zipfile

    path = Path(str(resume)).expanduser()
    folder = path if path.is_dir() else path.parent
    checkpoint = folder / CHECKPOINT_NAME if path.is_dir() else path
    # only a real checkpoint (torch's zip format) redirects: a text file or a typo must not get
    # this invocation's .hydra files written beside it; the run then fails with one clear line
    if not (checkpoint.is_file() and checkpoint.suffix == ".pt" and zipfile.is_zipfile(checkpoint)):
        return default
    _keep_hydra_files(folder)
    return str(folder)


def _keep_hydra_files(folder: Path) -> None:
    import shutil

    hydra_dir = folder / ".hydra"
    key = str(folder.resolve())
    if key in _HYDRA_KEPT or not (hydra_dir / "config.yaml").is_file():
        return
    taken = [int(p.stem.split(".")[1]) for p in hydra_dir.glob("config.*.yaml") if p.stem.split(".")[1].isdigit()]
    n = max(taken, default=0) + 1
    _HYDRA_KEPT[key] = n
    for name in ("config", "hydra", "overrides"):
        source, copy = hydra_dir / f"{name}.yaml", hydra_dir / f"{name}.{n}.yaml"
        if source.is_file():
            try:
                shutil.copyfile(source, copy)
            except OSError:  # a full disk: no empty copy left behind (train.py then says why in one line)
                copy.unlink(missing_ok=True)
                raise


def restore_hydra_files(folder: str | Path) -> bool:
    """Undo :func:`resume_run_dir`'s keeping for a resume that was refused before it began: the
    kept ``.hydra/*.<n>.yaml`` go back to ``.hydra/*.yaml`` (the run's record stays the run's own).
    Whether there was anything to restore."""
    import os

    folder = Path(folder)
    n = _HYDRA_KEPT.pop(str(folder.resolve()), None)
    if n is None:
        return False
    for name in ("config", "hydra", "overrides"):
        kept = folder / ".hydra" / f"{name}.{n}.yaml"
        if kept.is_file():
            os.replace(kept, folder / ".hydra" / f"{name}.yaml")
    return True


def find_checkpoint(path: str | Path) -> Path:
    """The checkpoint file for ``resume=``: a checkpoint file, or a run folder holding one."""
    path = Path(path).expanduser()
    folder = path if path.is_dir() else None
    if folder is not None:
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        # a sweep's folder, say: the run folders one or two levels down that hold one
        found = (
            []
            if folder is None
            else sorted(glob.glob(str(folder / "*" / CHECKPOINT_NAME)) + glob.glob(str(folder / "*" / "*" / CHECKPOINT_NAME)))
        )
        hint = f" (found: {', '.join(found[:3])})" if found else ""
        raise FileNotFoundError(f"resume: no checkpoint at {path}{hint}")
    return path


def check_finite_weights(state: dict, resume, names) -> None:
    """:class:`NonFiniteLossError` when one of the checkpoint's loss parameters ``names`` (in
    ``state["loss"]``; buffers such as a running mean not yet seen may be NaN) holds a NaN or an
    infinity: the resume would train from them."""
    weights = state.get("loss") or {}
    for name in names:
        tensor = weights.get(name)
        if torch.is_tensor(tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            kind = "NaN" if bool(torch.isnan(tensor).any()) else "infinite"
            older = [str(p) for _, p in checkpoint_files(find_checkpoint(resume).parent)][:-1]
            hint = f"resume from an older one ({', '.join(older[-2:])})" if older else "start a new run"
            raise NonFiniteLossError(
                f"non-finite parameter in the checkpoint {find_checkpoint(resume)}: {name} is {kind}; nothing was trained: {hint}"
            )


def load_checkpoint(path: str | Path, map_location=None) -> dict:
    return torch.load(find_checkpoint(path), map_location=map_location, weights_only=False)
