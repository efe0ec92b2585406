"""Train a policy-gradient agent: ``python -m pg_modules.app.train [algo=reinforce|a2c|ppo|ddpg|...] [env=cartpole|pong|...] [key=value ...]``
(``python train.py ...`` in a checkout is the same entry).

The on-policy algorithms train in :class:`~pg_modules.app.trainers.OnPolicyTrainer`, ``algo=ddpg``
in :class:`~pg_modules.app.trainers.OffPolicyTrainer`. Every hyperparameter is in ``conf/`` (shipped inside the
wheel as :mod:`pg_modules.conf`; see ``python -m pg_modules.app.train --cfg job``); each run
writes its config, CSV logs, learning curve and checkpoint to its run folder
(``outputs/<date>/<time>_<algo>_<env>``; ``-m`` sweeps go to ``multirun/``); ``resume=<run folder>``
goes on in that folder (``conf/config.yaml``'s ``hydra.run.dir``), its logs cut back to the checkpoint.

SIGINT (Ctrl-C) and SIGTERM end the current batch, write a checkpoint and exit with one line and
128 + the signal's number (130, 143); a second signal stops at once (the last checkpoint stays).
"""

from __future__ import annotations

import logging
import math
import os
import sys
from pathlib import Path

from pg_modules.app.process_settings import keep_freed_memory, limit_openmp_spin

limit_openmp_spin()  # before anything imports torch: libgomp reads it once, when torch loads it
keep_freed_memory()

try:  # Ctrl-C during the imports: one line, not an import traceback
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import DictConfig, OmegaConf

    from pg_modules.app.config import CONF_DIR, ConfigError
    from pg_modules.app.config.validation import validate
    from pg_modules.app.job_cores import pin_job_cores, release_job_cores
    from pg_modules.app.run_folder import (
        STATUS_FILE,
        disk_problem,
        first_line,
        folder_problem,
        lock_run_folder,
        machine_fault_line,
        release_run_folder,
    )
    from pg_modules.app.sweeps import read_status, record_job, write_status
except KeyboardInterrupt:
    print("interrupted before training started: nothing saved", file=sys.stderr)
    sys.exit(130)

log = logging.getLogger("pg_modules")


def _resume_dir(resume, default: str) -> str:
    """``hydra.run.dir``'s ``resume_dir`` resolver: the resumed run's folder, else ``default``
    (:func:`pg_modules.app.trainers.resume.resume_run_dir`; torch is imported only on a resume)."""
    if resume is None:
        return default
    from pg_modules.app.trainers.resume import resume_run_dir

    return resume_run_dir(resume, default)


if not OmegaConf.has_resolver("resume_dir"):
    OmegaConf.register_new_resolver("resume_dir", _resume_dir)


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base=None)
def main(cfg: DictConfig) -> float | None:
    """One run; in a sweep (``-m``) a failed run is recorded (``status.json``, the sweep's
    ``sweep_summary.csv``) and returns NaN so that the other jobs go on. Outside a sweep, an
    error no check foresaw (a bug) is one line too, its traceback in ``<run>/error.log``."""
    hydra_cfg = HydraConfig.get()
    run_dir = hydra_cfg.runtime.output_dir
    in_sweep = hydra_cfg.mode == RunMode.MULTIRUN
    try:
        busy = lock_run_folder(run_dir)
        if busy is not None:
            raise FolderBusy(f"config error: {busy}", 2)
        result = run(cfg, run_dir, hydra_cfg if in_sweep else None)
    except Interrupted as error:  # SIGINT / SIGTERM: one line, no traceback; a sweep stops too
        print(error, file=sys.stderr)
        _record(run_dir, "interrupted", error=str(error), exit_code=error.exit_code)
        sys.exit(error.exit_code)
    except RunFailed as error:
        print(error, file=sys.stderr)
        # a run already in this folder, a refused resume of it, or another process's: its record stays its own
        refused = isinstance(error, FolderBusy) or (error.exit_code == 2 and (cfg.resume or read_status(run_dir) is not None))
        if refused:  # .hydra as it was, status.json untouched
            from pg_modules.app.trainers.resume import restore_hydra_files

            restore_hydra_files(run_dir)
        _record(run_dir, "failed", error=str(error), exit_code=error.exit_code, status_file=not refused)
        if in_sweep:
            return math.nan
        sys.exit(error.exit_code)
    except Exception as error:
        line = f"{type(error).__name__}: {first_line(error)}"
        _record(run_dir, "failed", error=line, exit_code=1)
        if in_sweep:
            log.exception("job failed")  # the traceback goes to the job's own log
            return math.nan
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        where = _write_traceback(run_dir)
        print(
            f"error: {line} (not a known fault: the traceback is in {where}; HYDRA_FULL_ERROR=1 shows it here)", file=sys.stderr
        )
        sys.exit(1)
    finally:
        release_job_cores()
        if in_sweep:  # the next job of this process's sweep has its own folder
            release_run_folder(run_dir)
    _record(run_dir, "completed", result=result["eval_reward"])
    return result["eval_reward"]


def _record(run_dir: str, status: str, *, status_file: bool = True, **fields) -> None:
    """The run's ``status.json`` (unless ``status_file`` is false) and the sweep summary's row; a
    disk that cannot take them (full, read-only) does not hide the run's own one-line message."""
    if status_file:
        try:
            write_status(run_dir, status, **fields)
        except OSError:
            pass
    try:
        record_job(status, **fields)
    except OSError:
        pass


def _write_traceback(run_dir: str) -> str:
    import traceback

    path = Path(run_dir) / "error.log"
    try:
        path.write_text(traceback.format_exc())
    except OSError:
        return "(not written: the run folder is not writable)"
    return str(path)


class RunFailed(RuntimeError):
    """A run that ended with one clear line (a bad config, a resume that cannot go on, a
    non-finite loss, a fault of the machine) and the exit code of a single run: 2 for bad
    input, 1 for training and the machine."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


class Interrupted(RunFailed):
    """SIGINT or SIGTERM ended the run after a checkpoint was written (exit 128 + the signal)."""


class FolderBusy(RunFailed):
    """Another process holds the run folder's lock: nothing is written."""


def _out_of_memory(error: BaseException) -> bool:
    text = str(error)
    return isinstance(error, MemoryError) or "can't allocate memory" in text or "out of memory" in text.lower()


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
        from pg_modules.app.trainers import ResumeError, TrainingDiverged, trainer_class
        from pg_modules.app.trainers.errors import TrainingInterrupted

        try:
            trainer = trainer_class(cfg.algo.name)(cfg, run_dir)
        except (ResumeError, ConfigError) as error:  # a resume that cannot go on; an env the config does not fit
            raise RunFailed(f"config error: {error}", 2) from None
        except TrainingDiverged as error:  # a resumed checkpoint with NaN weights
            raise RunFailed(f"config error: resume = {cfg.resume!r}: {error}", 2) from None
        if cfg.resume:  # the run goes on (in this folder, by default): no longer completed, failed or interrupted
            (Path(run_dir) / STATUS_FILE).unlink(missing_ok=True)
        try:
            result = trainer.train()
        except TrainingDiverged as error:
            raise RunFailed(f"training stopped: {error}", 1) from None
        except TrainingInterrupted as error:
            raise Interrupted(str(error), error.exit_code) from None
    except KeyboardInterrupt as error:  # Ctrl-C before training started (or a second signal): the last checkpoint stays
        signum = error.args[0] if error.args and isinstance(error.args[0], int) else 2  # a plain Ctrl-C: SIGINT
        raise Interrupted(
            f"interrupted at once: nothing saved; the last checkpoint in {run_dir}, if any, stays", 128 + signum
        ) from None
    except OSError as error:  # disk full, read-only, no permission: the machine's fault
        raise RunFailed(machine_fault_line(error, run_dir), 1) from None
    except (MemoryError, RuntimeError) as error:
        if not _out_of_memory(error):
            raise
        first = first_line(error)
        raise RunFailed(
            f"machine error: out of memory ({first}): use smaller networks, batches or buffers; "
            f"the last checkpoint in {run_dir}, if any, is intact",
            1,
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


def _given_run_folder(argv) -> str | None:
    """The run folder a single run's command line names, if any: ``hydra.run.dir=``, else the
    folder of a ``resume=`` checkpoint (read with Hydra's parser: quotes and all)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    folder = resume = None
    for text in argv:
        if text.startswith("-"):
            return None  # a sweep, or Hydra's flags
        try:
            override = parser.parse_override(text)
        except Exception:  # noqa: BLE001 - override_error has said what is wrong already
            return None
        if override.key_or_group == "hydra.run.dir":
            folder = override.value()
            if not isinstance(folder, str) or "${" in folder:  # interpolated: Hydra resolves it (main() locks it)
                return None
        elif override.key_or_group == "resume":
            resume = override.value()
    if folder is None and resume not in (None, ""):
        path = Path(str(resume)).expanduser()
        folder = str(path if path.is_dir() else path.parent)
        if not Path(folder, ".hydra").is_dir():
            return None
    return None if folder is None else str(folder)


def cli() -> None:
    """``python -m pg_modules.app.train`` and ``python train.py``: :func:`main` with one-line errors,
    and the run folder's lock taken before Hydra writes into it."""
    try:
        # an unknown key or option, or a malformed override: one line and exit 2 (Hydra's own
        # message spans several lines and exits 1)
        from pg_modules.app.config.command_line import override_error

        line = override_error(sys.argv[1:], CONF_DIR)
        if line is not None:
            print(line, file=sys.stderr)
            sys.exit(2)
        folder = _given_run_folder(sys.argv[1:])
        if folder is not None:  # a read-only or full disk: one line before Hydra writes .hydra/ there
            problem = folder_problem(folder)
            problem = disk_problem(folder) if problem is None else f"machine error: run folder {folder} {problem}"
            if problem is not None:
                print(problem, file=sys.stderr)
                sys.exit(1)
            busy = lock_run_folder(folder)
            if busy is not None:
                print(f"config error: {busy}", file=sys.stderr)
                sys.exit(2)
        main()
    except KeyboardInterrupt:  # Ctrl-C while Hydra starts (before the run's own handling)
        print("interrupted before training started: nothing saved", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    cli()
