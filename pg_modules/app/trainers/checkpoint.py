"""Checkpoint files of a run folder: atomic writes, the numbered ones kept, the one ``resume=`` names.

Example:
    >>> import tempfile
    >>> run_dir = tempfile.mkdtemp()
    >>> path = save_checkpoint({"frames": 100}, run_dir, keep=2)
    >>> path.name, [frames for frames, _ in checkpoint_files(run_dir)], load_checkpoint(run_dir)["frames"]
    ('checkpoint.pt', [100], 100)
"""

from __future__ import annotations

import glob
import io
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import torch

from pg_modules.app.run_folder import CHECKPOINT_NAME
from pg_modules.app.trainers.errors import TrainingDiverged
from pg_modules.utils import fsync_path

__all__ = [
    "TMP_PATTERN",
    "checkpoint_files",
    "save_checkpoint",
    "make_latest",
    "find_checkpoint",
    "check_finite_weights",
    "load_checkpoint",
]

#: temporary files of checkpoint writes (a write killed midway leaves one: the next save removes it)
TMP_PATTERN = ".checkpoint-*.tmp"


def checkpoint_files(run_dir: str | Path) -> list[tuple[int, Path]]:
    """Returns the numbered checkpoints ``checkpoint-<frames>.pt`` of ``run_dir`` (``checkpoint.keep`` > 1).

    Args:
        run_dir: the run folder.

    Returns:
        ``(frames, path)`` of each, oldest first.
    """
    found = []
    for path in Path(run_dir).glob("checkpoint-*.pt"):
        frames = path.stem.removeprefix("checkpoint-")
        if frames.isdigit():
            found.append((int(frames), path))
    return sorted(found)


def save_checkpoint(state: dict, run_dir: str | Path, keep: int = 1) -> Path:
    """Writes ``state`` to ``<run_dir>/checkpoint.pt`` atomically (temp file, fsync, rename).

    A crash or ``kill -9`` mid-write leaves the previous checkpoint intact; the temporary file it
    leaves (``.checkpoint-*.tmp``) is removed by the next save. With ``keep`` > 1 the checkpoint
    is written as ``checkpoint-<frames>.pt`` and ``checkpoint.pt`` is (atomically) a hard link to
    it, the newest; the ``keep`` newest numbered files are kept, and any numbered file past
    ``state["frames"]`` (a stretch that a resume from an earlier checkpoint gave up) is removed.
    With ``keep`` = 1 only ``checkpoint.pt`` remains.

    Args:
        state: what to save; ``state["frames"]`` numbers the file.
        run_dir: the run folder (created if need be).
        keep: how many numbered checkpoints to keep.

    Returns:
        The path of ``checkpoint.pt``.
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
    """Makes ``run_dir/checkpoint.pt`` the resumed ``checkpoint``, atomically.

    Done before the logs are cut back to it: a resume that dies before its first save then
    resumes from the same point, never past logs it has cut.

    Args:
        checkpoint: the resumed checkpoint (an older ``checkpoint-<frames>.pt`` of ``run_dir``;
            any other file is left alone).
        run_dir: the run folder.
    """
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


def find_checkpoint(path: str | Path) -> Path:
    """Returns the checkpoint file of ``resume=``.

    Args:
        path: a checkpoint file, or a run folder holding ``checkpoint.pt``.

    Returns:
        The file; :class:`FileNotFoundError` when there is none (naming the run folders one or
        two levels down that hold one).
    """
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
    """Refuses a checkpoint whose parameters are not finite: the resume would train from them.

    Args:
        state: the checkpoint; its loss parameters are in ``state["loss"]``.
        resume: the ``resume=`` value (for the message).
        names: the parameters to check (buffers such as a running mean not yet seen may be NaN).

    Raises:
        TrainingDiverged: one of them holds a NaN or an infinity.
    """
    weights = state.get("loss") or {}
    for name in names:
        tensor = weights.get(name)
        if torch.is_tensor(tensor) and tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            kind = "NaN" if bool(torch.isnan(tensor).any()) else "infinite"
            older = [str(p) for _, p in checkpoint_files(find_checkpoint(resume).parent)][:-1]
            hint = f"resume from an older one ({', '.join(older[-2:])})" if older else "start a new run"
            raise TrainingDiverged(
                f"non-finite parameter in the checkpoint {find_checkpoint(resume)}: {name} is {kind}; nothing was trained: {hint}"
            )


def load_checkpoint(path: str | Path, map_location=None) -> dict:
    """Returns the checkpoint of ``path`` (:func:`find_checkpoint`), loaded onto ``map_location``."""
    return torch.load(find_checkpoint(path), map_location=map_location, weights_only=False)
