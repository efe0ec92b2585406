"""Faults: kill -9 at random moments and resume, SIGINT / SIGTERM, non-finite gradients and parameters."""

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pg_modules.app.trainers import OffPolicyTrainer, OnPolicyTrainer, TrainingDiverged
from pg_modules.app.trainers.checkpoint import checkpoint_files, load_checkpoint
from pg_modules.app.trainers.replay_buffer import BUFFER_DIR
from tests.helpers import ROOT, compose_cfg, run_cli

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

A2C = [
    "algo=a2c",
    "eval.interval_frames=4000",
    "eval.episodes=2",
    "eval.max_steps=50",
    "logger.interval_frames=200",
    "checkpoint.interval_frames=800",
    "logger.progress_bar=false",
]
DDPG = [
    "algo=ddpg",
    "env=pendulum",
    "algo.init_random_frames=100",
    "algo.learning_starts=100",
    "algo.batch_size=32",
    "algo.buffer_size=1000",
    "logger.interval_frames=50",
    "network.hidden=[32]",
    "eval.interval_frames=0",
    "eval.episodes=1",
    "eval.max_steps=20",
    "checkpoint.interval_frames=100",
    "logger.progress_bar=false",
]


def start(*overrides: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), *overrides],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def saved_version(path: Path):
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_ino, stat.st_mtime_ns


def wait_for_new_checkpoint(process: subprocess.Popen, run_dir: Path, timeout: float = 60) -> bool:
    """Until ``checkpoint.pt`` changes (this process saved one) or the process ends."""
    before = saved_version(run_dir / "checkpoint.pt")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and process.poll() is None:
        if saved_version(run_dir / "checkpoint.pt") not in (None, before):
            return True
        time.sleep(0.01)
    return False


def check_run_folder(run_dir: Path) -> list[dict]:
    """Every checkpoint loads; every CSV holds each frame at most once, in order; no leftovers."""
    states = [load_checkpoint(path) for _, path in checkpoint_files(run_dir)] + [load_checkpoint(run_dir)]
    for path in (run_dir / "logs" / "scalars").rglob("*.csv"):
        rows = np.loadtxt(path, delimiter=",", ndmin=2)
        assert np.all(np.diff(rows[:, 0]) > 0), f"{path}: frames repeated or out of order: {rows[:, 0]}"
    return states


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.slow  # six kill -9 cycles, ~45 s: .ci/run runs -m slow
def test_kill_9_at_random_moments_then_resume_completes_without_duplicated_rows(tmp_path):
    """SIGKILL six times (once during start-up, five times at random moments of training: mid
    batch, mid log row, mid save), resume=<folder> each time, then let it finish."""
    rng = random.Random(1234)
    run_dir = tmp_path / "run"
    total = ["total_frames=24000"]
    frames_seen, updates_seen, kills = [], [], 0
    process = start(*A2C, *total, f"hydra.run.dir={run_dir}")
    for attempt in range(6):
        if attempt == 1:  # a kill while the resumed process starts (imports, envs, the log cut)
            time.sleep(rng.uniform(0.5, 3.0))
        else:
            assert wait_for_new_checkpoint(process, run_dir), process.stderr.read() if process.poll() is not None else "no save"
            time.sleep(rng.uniform(0.0, 0.6))
        assert process.poll() is None, f"the run ended before kill {attempt}: {process.stderr.read()[-2000:]}"
        process.send_signal(signal.SIGKILL)
        process.wait()
        process.stderr.close()
        kills += 1
        state = check_run_folder(run_dir)[-1]
        assert not frames_seen or state["frames"] >= frames_seen[-1], "the checkpoint's frames went back"
        assert not updates_seen or state["updates"] >= updates_seen[-1]
        frames_seen.append(state["frames"])
        updates_seen.append(state["updates"])
        process = start(*A2C, *total, f"resume={run_dir}")  # continues in the same folder
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr[-3000:]
    assert kills >= 5 and frames_seen[-1] > frames_seen[0] > 0, frames_seen
    states = check_run_folder(run_dir)
    assert states[-1]["frames"] >= 24000 and states[-1]["frames"] >= frames_seen[-1]
    assert [s["frames"] for s in states] == sorted(s["frames"] for s in states)
    assert json.loads((run_dir / "status.json").read_text())["status"] == "completed"
    assert not list(run_dir.glob(".checkpoint-*")) and not list((run_dir / "logs").rglob(".*.tmp"))
    # each invocation's config kept (the one killed during its start-up may have been killed before Hydra wrote it)
    assert kills - 1 <= len(list((run_dir / ".hydra").glob("config.*.yaml"))) <= kills
    # the curve is whole: a training row every logger.interval_frames from the start to the end
    steps = np.loadtxt(run_dir / "logs" / "scalars" / "train" / "fps.csv", delimiter=",", ndmin=2)[:, 0]
    assert steps[0] == 40 and steps[-1] == states[-1]["frames"] and np.diff(steps).max() <= 240


@pytest.mark.slow  # three kill -9 cycles with the buffer, ~35 s: .ci/run runs -m slow
def test_kill_9_of_an_off_policy_run_keeps_its_buffer_usable(tmp_path):
    rng = random.Random(7)
    run_dir = tmp_path / "run"
    total = ["total_frames=1500"]
    seen = []
    process = start(*DDPG, *total, f"hydra.run.dir={run_dir}")
    for _ in range(3):
        assert wait_for_new_checkpoint(process, run_dir)
        time.sleep(rng.uniform(0.0, 0.4))
        assert process.poll() is None
        process.send_signal(signal.SIGKILL)
        process.wait()
        process.stderr.close()
        state = check_run_folder(run_dir)[-1]
        assert not seen or state["frames"] >= seen[-1]
        seen.append(state["frames"])
        buffer_meta = json.loads((run_dir / BUFFER_DIR / "buffer.json").read_text())
        assert buffer_meta["write_count"] >= state["replay_buffer"]["write_count"]
        process = start(*DDPG, *total, f"resume={run_dir}")
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr[-3000:]
    state = check_run_folder(run_dir)[-1]
    assert state["frames"] == 1500 and state["replay_buffer"]["transitions"] == 1000
    # one update per frame after the first 100, whatever the kills (the buffer came back each time)
    assert state["updates"] == 1400


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigint_and_sigterm_save_a_checkpoint_and_exit_in_one_line(tmp_path, signum, code):
    run_dir = tmp_path / "run"
    process = start(*A2C, "total_frames=1000000", f"hydra.run.dir={run_dir}")
    assert wait_for_new_checkpoint(process, run_dir)
    first = load_checkpoint(run_dir)["frames"]
    time.sleep(0.3)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr[-3000:]
    assert "Traceback" not in stderr
    state = load_checkpoint(run_dir)
    name = signal.Signals(signum).name
    assert stderr.strip().splitlines()[-1] == (
        f"{name}: interrupted at frame {state['frames']}: checkpoint saved in {run_dir}; resume={run_dir} continues"
    )
    assert state["frames"] >= first > 0
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "interrupted" and status["exit_code"] == code
    check_run_folder(run_dir)


def test_a_second_sigterm_stops_at_once_with_sigterms_code(tmp_path):
    run_dir = tmp_path / "run"
    process = start(*A2C, "total_frames=1000000", f"hydra.run.dir={run_dir}")
    assert wait_for_new_checkpoint(process, run_dir)
    process.send_signal(signal.SIGTERM)
    process.send_signal(signal.SIGTERM)  # before the batch ends, or during its save
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 143, stderr[-3000:]  # 128 + SIGTERM either way (not Ctrl-C's 130)
    assert "Traceback" not in stderr
    assert load_checkpoint(run_dir)["frames"] > 0  # a checkpoint stays loadable


# ------------------------------------------------------------------ non-finite steps
@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_an_update_that_overflows_the_weights_stops_the_run_and_saves_nothing(tmp_path):
    """optim.lr=3e38: finite losses and gradients, then an RMSprop step to infinite weights."""
    assert run_cli(*A2C, "total_frames=1600", f"hydra.run.dir={tmp_path}").returncode == 0
    before = {path.name: sha(path) for path in tmp_path.glob("checkpoint*.pt")}
    result = run_cli(*A2C, "total_frames=3200", "optim.lr=3e38", f"resume={tmp_path}")
    assert result.returncode == 1, result.stderr[-3000:]
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith("training stopped: non-finite parameter after update 41 at frame 1640 (last losses: loss_objective=")
    assert "_network_params." in last and " is infinite; nothing was saved" in last
    assert last.endswith(f"the last checkpoint in {tmp_path} (frame 1600) is kept")
    assert {path.name: sha(path) for path in tmp_path.glob("checkpoint*.pt")} == before
    status = json.loads((tmp_path / "status.json").read_text())
    assert status["status"] == "failed" and status["exit_code"] == 1 and status["error"] == last


def test_a_non_finite_gradient_stops_before_the_step_naming_the_parameter(tmp_path):
    trainer = OnPolicyTrainer(compose_cfg(*A2C, "total_frames=400"), tmp_path)
    saved = trainer.save().read_bytes()
    weights = trainer.flat_parameters.detach().clone()
    name, param = next(iter(trainer.loss.named_parameters()))
    param.register_hook(lambda grad: torch.full_like(grad, float("nan")))
    with pytest.raises(TrainingDiverged) as error:
        trainer.train()
    message = str(error.value)
    assert message.startswith("non-finite gradient at frame 40, update 1 (loss_objective=")
    assert f"gradient of {name} is NaN; nothing was stepped" in message and "(frame 0) is kept" in message
    assert torch.equal(trainer.flat_parameters.detach(), weights), "the step was taken"
    assert (tmp_path / "checkpoint.pt").read_bytes() == saved


def test_a_non_finite_off_policy_step_keeps_checkpoint_and_buffer(tmp_path):
    """DDPG: a step that leaves a critic weight infinite stops the run; checkpoint.pt and the
    saved replay buffer stay as the last save wrote them, and a resume goes on from them."""
    OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=300"), tmp_path).train()
    files = sorted(p for p in tmp_path.rglob("*") if p.is_file() and ("checkpoint" in p.name or BUFFER_DIR in str(p)))
    before = {str(p): sha(p) for p in files}
    trainer = OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=600", f"resume={tmp_path}"), tmp_path)
    step, calls = trainer.optimizer.step, []

    def overflowing_step(*args, **kwargs):
        step(*args, **kwargs)
        calls.append(1)
        if len(calls) == 30:
            with torch.no_grad():
                next(iter(trainer.loss.value_network_params.values(True, True))).data.view(-1)[0] = float("inf")

    trainer.optimizer.step = overflowing_step
    # tuned/ddpg_pendulum.yaml: two optimizer steps per update (critic, then actor), so the 30th
    # step is update 215's, at frame 315
    with pytest.raises(TrainingDiverged, match=r"non-finite parameter after update 215 at frame 315 .*value_network_params"):
        trainer.train()
    assert {str(p): sha(p) for p in files} == before
    resumed = OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=400", f"resume={tmp_path}"), tmp_path)
    assert len(resumed.buffer) == 300 and resumed.buffer.write_count == 300
    result = resumed.train()
    assert result["updates"] == 300 and load_checkpoint(tmp_path)["replay_buffer"]["write_count"] == 400


def test_sigterm_in_an_off_policy_run_saves_checkpoint_and_buffer_of_the_batch(tmp_path):
    """In-process: the handler lets the batch finish, the run saves (buffer included) and raises
    TrainingInterrupted; a resume goes on from exactly there."""
    from pg_modules.app.trainers.errors import TrainingInterrupted

    trainer = OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=600"), tmp_path)
    update = trainer._update

    def update_then_signal(batch, frames_before_batch):
        metrics = update(batch, frames_before_batch)
        if trainer.frames == 250:
            os.kill(os.getpid(), signal.SIGTERM)
        return metrics

    trainer._update = update_then_signal
    previous = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingInterrupted) as error:
        trainer.train()
    assert signal.getsignal(signal.SIGTERM) is previous, "the handlers are restored"
    assert error.value.exit_code == 143 and error.value.frames == 250
    state = load_checkpoint(tmp_path)
    assert state["frames"] == 250 and state["updates"] == 150 and state["replay_buffer"]["write_count"] == 250
    resumed = OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=600", f"resume={tmp_path}"), tmp_path)
    assert len(resumed.buffer) == 250
    assert resumed.train()["updates"] == 500
