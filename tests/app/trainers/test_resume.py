"""resume=<run folder>: the run goes on in its folder (logs cut back to the checkpoint, every
invocation's .hydra kept), the last checkpoint.keep checkpoints, what a resume takes from its config."""

import json
import os

import numpy as np
import pytest
import torch

from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.app.trainers.checkpoint import checkpoint_files, load_checkpoint, save_checkpoint
from pg_modules.app.trainers.resume import cut_logs, resume_run_dir
from tests.helpers import compose_cfg, run_cli

A2C = [
    "algo=a2c",
    "eval.interval_frames=800",
    "eval.episodes=2",
    "eval.max_steps=50",
    "logger.interval_frames=200",
    "checkpoint.interval_frames=400",
    "logger.progress_bar=false",
]


def rows(run_dir, name):
    return np.loadtxt(run_dir / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def test_save_checkpoint_keeps_the_last_k_and_removes_leftovers(tmp_path):
    (tmp_path / ".checkpoint-killed.tmp").write_bytes(b"")  # a write killed midway
    for frames in (100, 200, 300, 400):
        save_checkpoint({"frames": frames}, tmp_path, keep=3)
    assert [f for f, _ in checkpoint_files(tmp_path)] == [200, 300, 400]
    assert load_checkpoint(tmp_path)["frames"] == 400
    assert os.path.samefile(tmp_path / "checkpoint.pt", tmp_path / "checkpoint-400.pt")
    assert not list(tmp_path.glob(".checkpoint-*"))
    # a resume from checkpoint-300.pt gave up the stretch after it: its next save drops checkpoint-400.pt
    save_checkpoint({"frames": 350}, tmp_path, keep=3)
    assert [f for f, _ in checkpoint_files(tmp_path)] == [200, 300, 350]
    save_checkpoint({"frames": 500}, tmp_path, keep=1)  # keep=1: checkpoint.pt alone
    assert checkpoint_files(tmp_path) == [] and load_checkpoint(tmp_path)["frames"] == 500


def test_cut_logs_drops_rows_past_the_checkpoint_and_torn_lines(tmp_path):
    folder = tmp_path / "logs" / "scalars" / "train"
    folder.mkdir(parents=True)
    (folder / "loss.csv").write_text("40,1.0\n80,2.0\n120,3.0\n160,4")  # 160: torn by a kill
    (folder / "lr.csv").write_text("40,0.1\n80,0.1\n")
    (tmp_path / "videos").mkdir()
    for frames in (80, 120):
        (tmp_path / "videos" / f"eval_{frames}.mp4").write_bytes(b"x")
    assert cut_logs(tmp_path, 80) == 2
    assert (folder / "loss.csv").read_text() == "40,1.0\n80,2.0\n"
    assert (folder / "lr.csv").read_text() == "40,0.1\n80,0.1\n"
    assert [p.name for p in (tmp_path / "videos").iterdir()] == ["eval_80.mp4"]


def test_resume_run_dir_is_the_resumed_folder(tmp_path):
    assert resume_run_dir(None, "outputs/new") == "outputs/new"
    assert resume_run_dir(str(tmp_path), "outputs/new") == "outputs/new", "no checkpoint there: a new folder"
    save_checkpoint({"frames": 1}, tmp_path)
    assert resume_run_dir(str(tmp_path), "outputs/new") == str(tmp_path)
    assert resume_run_dir(str(tmp_path / "checkpoint.pt"), "outputs/new") == str(tmp_path)
    # a file that is not a checkpoint never gets a run's .hydra files written beside it
    notes = tmp_path / "notes" / "notes.txt"
    notes.parent.mkdir()
    notes.write_text("not a checkpoint")
    assert resume_run_dir(str(notes), "outputs/new") == "outputs/new"
    (notes.parent / "checkpoint.pt").write_text("truncated")
    assert resume_run_dir(str(notes.parent), "outputs/new") == "outputs/new"


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_resume_goes_on_in_its_folder_with_the_new_learning_rate(tmp_path):
    """resume=<folder> alone: the same folder; rows logged after the checkpoint (a kill) are
    cut; the curve goes on in one file per scalar; the earlier .hydra files are kept; the new
    optim.lr takes effect; status.json is the new run's."""
    run = tmp_path / "run"
    assert run_cli(*A2C, "total_frames=1200", f"hydra.run.dir={run}").returncode == 0
    saved = load_checkpoint(run)["frames"]
    with open(run / "logs" / "scalars" / "train" / "fps.csv", "a") as f:  # rows of a stretch lost to a kill
        f.write(f"{saved + 40},1.0\n{saved + 80},1.0\n")
    result = run_cli(*A2C, "total_frames=2400", "optim.lr=0.0123", f"resume={run}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"], "no new run folder"
    fps = rows(run, "train/fps")[:, 0]
    assert np.all(np.diff(fps) > 0) and fps[0] == 40 and fps[-1] == 2400
    lr = rows(run, "train/lr")
    assert np.all(lr[lr[:, 0] <= saved, 1] == 0.0007) and np.all(lr[lr[:, 0] > saved, 1] == 0.0123)
    evals = rows(run, "eval/reward_mean")[:, 0]
    assert list(evals) == [800, 1200, 1600, 2400]
    hydra = run / ".hydra"
    assert "total_frames=1200" in (hydra / "overrides.1.yaml").read_text()
    assert "optim.lr=0.0123" in (hydra / "overrides.yaml").read_text()
    assert "lr: 0.0123" in (hydra / "config.yaml").read_text() and "lr: 0.0123" not in (hydra / "config.1.yaml").read_text()
    assert json.loads((run / "status.json").read_text())["status"] == "completed"
    assert load_checkpoint(run)["frames"] == 2400 and load_checkpoint(run)["config"]["optim"]["lr"] == 0.0123


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_resume_into_another_folder_leaves_the_first_one_alone(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert run_cli(*A2C, "total_frames=800", f"hydra.run.dir={first}").returncode == 0
    before = {p.name: p.read_bytes() for p in (first / "logs" / "scalars" / "train").iterdir()}
    result = run_cli(*A2C, "total_frames=1200", f"resume={first / 'checkpoint.pt'}", f"hydra.run.dir={second}")
    assert result.returncode == 0, result.stderr[-3000:]
    assert {p.name: p.read_bytes() for p in (first / "logs" / "scalars" / "train").iterdir()} == before
    assert rows(second, "train/fps")[0, 0] > 800 and not list((first / ".hydra").glob("config.*.yaml"))


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_a_refused_resume_keeps_the_run_and_its_record(tmp_path):
    """A change the checkpoint cannot honour is refused in one line; the checkpoint, logs and
    status.json of the run stay as they were."""
    assert run_cli(*A2C, "total_frames=400", f"hydra.run.dir={tmp_path}").returncode == 0
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and ".hydra" not in p.parts}
    for change, expected in (("optim=adam", "optim=rmsprop"), ("network.hidden=[8]", "does not fit this run's model")):
        result = run_cli(*A2C, "total_frames=800", change, f"resume={tmp_path}")
        assert result.returncode == 2
        last = result.stderr.strip().splitlines()[-1]
        assert last.startswith("config error: resume = ") and expected in last
    after = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file() and ".hydra" not in p.parts}
    assert after == before


def test_a_resumed_trainer_takes_lr_from_its_config_and_the_rest_from_the_checkpoint(tmp_path):
    first = OnPolicyTrainer(compose_cfg(*A2C, "total_frames=400"), tmp_path / "a")
    first.train()
    resumed = OnPolicyTrainer(compose_cfg(*A2C, "total_frames=800", "optim.lr=0.05", f"resume={tmp_path / 'a'}"), tmp_path / "b")
    try:
        assert resumed.optimizer.param_groups[0]["lr"] == 0.05
        assert torch.equal(resumed.flat_parameters.detach(), first.flat_parameters.detach())
        assert resumed.frames == first.frames and resumed.updates == first.updates
        saved = load_checkpoint(tmp_path / "a")["optimizer"]["state"][0]["square_avg"]
        assert torch.equal(resumed.optimizer.state_dict()["state"][0]["square_avg"], saved)
    finally:
        resumed.collector.shutdown()


@pytest.mark.parametrize("keep", [1, 3])
def test_checkpoint_keep(tmp_path, keep):
    trainer = OnPolicyTrainer(compose_cfg(*A2C, "total_frames=2000", f"checkpoint.keep={keep}"), tmp_path)
    trainer.train()
    kept = [f for f, _ in checkpoint_files(tmp_path)]
    assert kept == ([] if keep == 1 else [1200, 1600, 2000])
    assert load_checkpoint(tmp_path)["frames"] == 2000


def test_resuming_an_older_checkpoint_makes_it_the_latest_before_cutting_logs(tmp_path):
    OnPolicyTrainer(compose_cfg(*A2C, "total_frames=2000", "checkpoint.keep=3"), tmp_path).train()
    older = tmp_path / "checkpoint-1200.pt"
    OnPolicyTrainer(compose_cfg(*A2C, "total_frames=2000", "checkpoint.keep=3", f"resume={older}"), tmp_path)
    # killed before its first save, the run resumes from 1200 again, not past the logs it cut
    assert load_checkpoint(tmp_path)["frames"] == 1200
    assert rows(tmp_path, "eval/reward_mean")[:, 0].max() <= 1200


@pytest.mark.slow  # a CLI subprocess run (10-20 s): pytest -m slow, which .ci/run runs
def test_a_refused_resume_leaves_the_runs_hydra_record(tmp_path):
    run = tmp_path / "run"
    done = run_cli(*A2C, "total_frames=400", f"hydra.run.dir={run}")
    assert done.returncode == 0, done.stderr
    before = {p.name: p.read_text() for p in (run / ".hydra").iterdir()}
    refused = run_cli(*A2C, "algo=ppo", f"resume={run}")
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert {p.name: p.read_text() for p in (run / ".hydra").iterdir()} == before
    assert json.loads((run / "status.json").read_text())["status"] == "completed"


def test_a_reinforce_checkpoint_saved_with_its_coefficients_in_the_state_still_resumes(tmp_path):
    """ReinforceLoss's entropy_coeff / critic_coeff left its state_dict (TorchRL's keys); a
    checkpoint written before, which holds them, resumes, and the run's config sets them."""
    overrides = ["total_frames=600", "eval.episodes=1", "eval.max_steps=50", "logger.progress_bar=false"]
    run_dir = tmp_path / "run"
    OnPolicyTrainer(compose_cfg(*overrides), run_dir).train()
    state = load_checkpoint(run_dir)
    assert "entropy_coeff" not in state["loss"]
    state["loss"]["entropy_coeff"], state["loss"]["critic_coeff"] = torch.tensor(0.5), torch.tensor(3.0)  # the old layout
    save_checkpoint(state, run_dir, keep=3)
    resumed = OnPolicyTrainer(
        compose_cfg(*overrides, f"resume={run_dir}", "total_frames=1200", "algo.entropy_coeff=0.01"), run_dir
    )
    assert resumed.loss.entropy_coeff.item() == pytest.approx(0.01) and resumed.loss.critic_coeff.item() == 1.0
    assert resumed.train()["frames"] > 600
