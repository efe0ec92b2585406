"""Faults of a shared machine around a run folder: two processes, a full disk, a read-only file
system, a kill before the first checkpoint, and budgets and signals in a batch that never ends.
Each ends in one line and leaves what was already written as it was. The disk faults mount a
small tmpfs (root only; skipped elsewhere)."""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pg_modules.app.run_folder import lock_run_folder
from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.app.trainers.checkpoint import load_checkpoint
from pg_modules.app.trainers.collectors import frames_collected
from tests.app.trainers.test_faults import A2C, check_run_folder, start, wait_for_new_checkpoint
from tests.helpers import compose_cfg, run_cli

QUICK = ["algo=a2c", "eval.interval_frames=0", "eval.episodes=1", "eval.max_steps=20", "logger.progress_bar=false"]


def digests(folder: Path, skip=()) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not any(part in skip for part in p.relative_to(folder).parts)
    }


def one_line(result, code: int) -> str:
    lines = result.stderr.strip().splitlines()
    assert result.returncode == code and len(lines) == 1, (result.returncode, result.stderr[-3000:])
    return lines[0]


@pytest.fixture
def small_disk(tmp_path):
    """A 4 MB tmpfs (root only)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


# ------------------------------------------------------------------------- the lock
def test_the_lock_is_refused_while_another_process_holds_it_and_free_after_a_kill_9(tmp_path):
    folder = tmp_path / "run"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"from pg_modules.app.run_folder import lock_run_folder as l; l({str(folder)!r}); print('held', flush=True); input()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        line = lock_run_folder(folder)
        assert line is not None and line.startswith(f"run folder {folder} is in use by another train.py process")
    finally:
        holder.kill()
        holder.wait()
    assert lock_run_folder(folder) is None  # the OS released the killed process's lock


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_a_second_process_in_a_running_runs_folder_is_refused_and_changes_nothing(tmp_path):
    run_dir = tmp_path / "run"
    first = start(*A2C, "total_frames=10000000", f"hydra.run.dir={run_dir}")
    try:
        assert wait_for_new_checkpoint(first, run_dir)
        hydra_before = digests(run_dir / ".hydra")
        for second in ([f"resume={run_dir}"], [f"hydra.run.dir={run_dir}", "seed=7"]):
            line = one_line(run_cli(*A2C, *second, timeout=120), 2)
            assert line == (
                f"config error: run folder {run_dir} is in use by another train.py process: wait for it to end "
                "(or stop it), or choose another hydra.run.dir; nothing here was changed"
            )
            assert digests(run_dir / ".hydra") == hydra_before  # no config.<n>.yaml, no seed 7
            assert not (run_dir / "status.json").exists()
    finally:
        first.send_signal(signal.SIGTERM)
        _, stderr = first.communicate(timeout=60)
    assert first.returncode == 143, stderr[-2000:]
    check_run_folder(run_dir)


# ---------------------------------------------------------------------- disk faults
@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_a_full_disk_stops_in_one_line_keeps_the_checkpoint_and_resumes_once_freed(small_disk):
    run_dir = small_disk / "run"
    process = start(
        *QUICK, "total_frames=100000000", "checkpoint.interval_frames=400", "checkpoint.keep=100000", f"hydra.run.dir={run_dir}"
    )
    assert wait_for_new_checkpoint(process, run_dir)
    filler = small_disk / "filler"
    free = os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize
    filler.write_bytes(b"\0" * max(free - 60_000, 0))  # room for a checkpoint or two more
    _, stderr = process.communicate(timeout=120)
    lines = stderr.strip().splitlines()
    assert process.returncode == 1 and "Traceback" not in stderr, stderr[-3000:]
    assert lines[-1].startswith("machine error: No space left on device") and lines[-1].endswith(
        f"free space on that disk, then resume={run_dir} (the last checkpoint there is intact)"
    ), lines[-1]
    state = load_checkpoint(run_dir)  # the last good checkpoint loads
    before = digests(run_dir)
    # resuming in place on the full disk: one line, nothing written (no empty .hydra/config.<n>.yaml)
    filler.write_bytes(filler.read_bytes() + b"\0" * (os.statvfs(small_disk).f_bavail * os.statvfs(small_disk).f_frsize))
    line = one_line(run_cli(*QUICK, f"resume={run_dir}", f"total_frames={state['frames'] + 400}", timeout=120), 1)
    assert line.startswith(f"machine error: the disk of {run_dir} has ") and line.endswith("nothing was changed"), line
    assert digests(run_dir) == before
    filler.unlink()
    result = run_cli(*QUICK, f"resume={run_dir}", f"total_frames={state['frames'] + 400}", timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert load_checkpoint(run_dir)["frames"] >= state["frames"] + 400
    check_run_folder(run_dir)


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_a_read_only_run_folder_is_one_line_and_nothing_changes(small_disk):
    run_dir = small_disk / "run"
    assert run_cli(*QUICK, "total_frames=200", f"hydra.run.dir={run_dir}", timeout=120).returncode == 0
    before = digests(run_dir)
    assert subprocess.run(["mount", "-o", "remount,ro", str(small_disk)]).returncode == 0
    line = one_line(run_cli(*QUICK, f"resume={run_dir}", "total_frames=400", timeout=120), 1)
    assert line.startswith(f"machine error: run folder {run_dir} cannot be written: ") and "read-only file system" in line, line
    line = one_line(run_cli(*QUICK, f"hydra.run.dir={small_disk / 'other'}", timeout=120), 2)
    assert line.startswith(
        f"config error: hydra.run.dir = '{small_disk / 'other'}': cannot be created: {small_disk} is on a read-only"
    )
    assert digests(run_dir) == before


# ------------------------------------------------------------- a kill before the first save
@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_a_run_killed_before_its_first_checkpoint_can_be_started_over_in_its_folder(tmp_path):
    run_dir = tmp_path / "run"
    assert run_cli(*QUICK, "total_frames=200", f"hydra.run.dir={run_dir}", timeout=120).returncode == 0
    # what a kill during the first save leaves: config, logs, a torn temporary file, no checkpoint
    for path in [*run_dir.glob("checkpoint*.pt"), run_dir / "status.json"]:
        path.unlink()
    (run_dir / ".checkpoint-torn.tmp").write_bytes(b"PK\x03\x04 torn")
    line = one_line(run_cli(*QUICK, f"resume={run_dir}", f"hydra.run.dir={tmp_path / 'refused'}", timeout=120), 2)
    assert line == (
        f"config error: resume = '{run_dir}': no checkpoint in this run folder yet (the run stopped before its "
        f"first save): start it over in it with hydra.run.dir={run_dir}"
    )
    result = run_cli(*QUICK, "total_frames=200", f"hydra.run.dir={run_dir}", timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "stopped before its first checkpoint: starting it over" in result.stdout + result.stderr
    assert load_checkpoint(run_dir)["frames"] >= 200 and not list(run_dir.glob(".checkpoint-*.tmp"))
    check_run_folder(run_dir)  # each frame once: the old rows went


# ------------------------------------------------------- budgets and signals mid-batch
def test_the_budget_ends_a_batch_of_whole_episodes_mid_rollout(tmp_path):
    cfg = compose_cfg(*QUICK[1:], "collector.episodes_per_batch=100000", "total_frames=1000", "env.num_envs=4")
    trainer = OnPolicyTrainer(cfg, tmp_path)
    result = trainer.train()
    assert result["frames"] == 0  # no batch of 100000 episodes was finished
    # collection stopped in the first collector chunk (of 512 frames) that reached the budget
    assert 1000 <= frames_collected(trainer.collector) < 1000 + 512


def test_sigterm_ends_a_batch_that_would_never_end(tmp_path):
    run_dir = tmp_path / "run"
    process = start(*QUICK[1:], "collector.episodes_per_batch=100000", "total_frames=1000000000", f"hydra.run.dir={run_dir}")
    deadline = time.monotonic() + 120
    while not (run_dir / "logs").exists() and time.monotonic() < deadline:  # the run has started collecting
        time.sleep(0.05)
    time.sleep(1.0)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)  # without the mid-batch stop this never returns
    assert process.returncode == 143, stderr[-3000:]
    assert stderr.strip().splitlines()[-1] == (
        f"SIGTERM: interrupted at frame 0: checkpoint saved in {run_dir}; resume={run_dir} continues"
    )


def test_a_sweeps_finished_job_gives_its_folder_back(tmp_path):
    from pg_modules.app.run_folder import release_run_folder

    folder = tmp_path / "job"
    assert lock_run_folder(folder) is None
    release_run_folder(folder)
    other = subprocess.run(
        [sys.executable, "-c", f"from pg_modules.app.run_folder import lock_run_folder as l; print(l({str(folder)!r}))"],
        capture_output=True,
        text=True,
    )
    assert other.stdout.strip() == "None", other.stdout + other.stderr  # another process may take it now


def test_a_resumed_run_at_its_budget_collects_no_further_batch(tmp_path):
    overrides = ["algo=a2c", *QUICK[1:], "total_frames=1000"]  # 8 envs x 5 steps: 25 batches of 40
    first = OnPolicyTrainer(compose_cfg(*overrides), tmp_path).train()
    assert first["frames"] == 1000
    again = OnPolicyTrainer(compose_cfg(*overrides, f"resume={tmp_path}"), tmp_path).train()
    assert again["frames"] == 1000 and again["updates"] == first["updates"]
    odd = OnPolicyTrainer(compose_cfg(*overrides, f"resume={tmp_path}", "total_frames=1079"), tmp_path).train()
    assert odd["frames"] == 1040  # the last batch that ends within 1079
