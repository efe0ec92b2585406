"""What a resume does to the run folder it goes on in: the folder itself (``hydra.run.dir``), the
earlier invocations' ``.hydra`` files kept, the logs cut back to the checkpoint.

Example:
    >>> resume_run_dir(None, "outputs/x")
    'outputs/x'
"""

from __future__ import annotations

import os
import shutil
import zipfile
from pathlib import Path

from pg_modules.app.run_folder import CHECKPOINT_NAME, HYDRA_FOLDER, SCALARS_FOLDER, VIDEOS_FOLDER, hydra_file, is_run_folder
from pg_modules.utils import atomic_write_text

__all__ = ["cut_logs", "resume_run_dir", "restore_hydra_files", "HYDRA_RECORDS"]

#: the ``.hydra/<name>.yaml`` files each invocation writes, kept as ``<name>.<n>.yaml`` by a resume
HYDRA_RECORDS = ("config", "hydra", "overrides")


def cut_logs(run_dir: str | Path, frames: int) -> int:
    """Cuts every CSV under ``<run_dir>/logs/scalars`` back to its rows at ``frames`` or before.

    A resume from the checkpoint at ``frames`` so drops the rows logged after it, up to a kill,
    and logs them again; a torn last line (a kill mid-write) goes too. Each file is rewritten
    atomically. Evaluation videos past ``frames`` are removed.

    Args:
        run_dir: the run folder.
        frames: the resumed checkpoint's frames.

    Returns:
        The number of rows dropped.
    """
    run_dir = Path(run_dir)
    dropped = 0
    scalars = run_dir / SCALARS_FOLDER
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
    for video in (run_dir / VIDEOS_FOLDER).glob("eval_*.mp4"):
        number = video.stem.removeprefix("eval_")
        if number.isdigit() and int(number) > frames:
            video.unlink(missing_ok=True)
    return dropped


# run folder -> the number n of the .hydra/*.<n>.yaml copies this process kept: Hydra calls the
# resolver more than once per invocation, and train.py's refusal undoes the copies it made
_HYDRA_KEPT: dict[str, int] = {}


def resume_run_dir(resume, default: str) -> str:
    """Returns ``hydra.run.dir`` for ``resume=`` (the ``resume_dir`` resolver of ``conf/config.yaml``).

    A resumed run so goes on in its own folder; before Hydra writes this invocation's
    ``.hydra/{config,hydra,overrides}.yaml`` there, the previous ones are kept as
    ``.hydra/config.<n>.yaml`` (and ``hydra.<n>``, ``overrides.<n>``), n = 1, 2, ... in order.

    Args:
        resume: the ``resume=`` value: a run folder, a checkpoint file in one, or ``None``.
        default: the run folder of a run that resumes nothing.

    Returns:
        The folder of ``resume`` when it holds a checkpoint, else ``default``.

    Example:
        >>> resume_run_dir("no/such/run", "outputs/x")
        'outputs/x'
    """
    if resume is None or str(resume) in ("", "None", "null"):
        return default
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
    """Copies ``folder``'s ``.hydra/<name>.yaml`` to ``.hydra/<name>.<n>.yaml``, the next free n, once per process."""
    hydra_dir = folder / HYDRA_FOLDER
    key = str(folder.resolve())
    if key in _HYDRA_KEPT or not is_run_folder(folder):
        return
    taken = [int(p.stem.split(".")[1]) for p in hydra_dir.glob("config.*.yaml") if p.stem.split(".")[1].isdigit()]
    n = max(taken, default=0) + 1
    _HYDRA_KEPT[key] = n
    for name in HYDRA_RECORDS:
        source, copy = hydra_file(folder, name), hydra_file(folder, f"{name}.{n}")
        if source.is_file():
            try:
                shutil.copyfile(source, copy)
            except OSError:  # a full disk: no empty copy left behind (train.py then says why in one line)
                copy.unlink(missing_ok=True)
                raise


def restore_hydra_files(folder: str | Path) -> bool:
    """Undoes :func:`resume_run_dir`'s keeping for a resume that was refused before it began.

    The kept ``.hydra/*.<n>.yaml`` go back to ``.hydra/*.yaml`` (the run's record stays the run's own).

    Args:
        folder: the run folder.

    Returns:
        Whether there was anything to restore.
    """
    folder = Path(folder)
    n = _HYDRA_KEPT.pop(str(folder.resolve()), None)
    if n is None:
        return False
    for name in HYDRA_RECORDS:
        kept = hydra_file(folder, f"{name}.{n}")
        if kept.is_file():
            os.replace(kept, hydra_file(folder, name))
    return True
