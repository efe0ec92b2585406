"""A saved replay buffer that cannot come back wrong: a resume checks ``replay_buffer/`` (its
manifest of sizes and checksums) and refuses a damaged copy in one line, the run folder left as it
was; ``algo.buffer_on_resume=refill`` goes on with an empty buffer instead."""

import json
import logging
import os
import shutil

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.train import RunFailed, run
from pg_modules.app.trainers import OffPolicyTrainer
from pg_modules.app.trainers.checkpoint import load_checkpoint
from pg_modules.app.trainers.replay_buffer import (
    BUFFER_DIR,
    ReplayBufferError,
    load_replay_buffer,
    save_replay_buffer,
    verify_replay_buffer,
)
from tests.app.trainers.test_faults import DDPG as FAULTS_DDPG
from tests.helpers import compose_cfg, run_cli

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

# test_faults' tiny DDPG run, saving twice: a whole copy, then an incremental one
DDPG = [*FAULTS_DDPG, "checkpoint.interval_frames=150"]
REFILL = "or pass algo.buffer_on_resume=refill to go on with an empty buffer that collects algo.learning_starts (100) transitions before updating again"


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A finished 300-frame DDPG run of the CLI (its .hydra, status.json, logs, checkpoints, buffer)."""
    folder = tmp_path_factory.mktemp("saved") / "run"
    result = run_cli(*DDPG, "total_frames=300", f"hydra.run.dir={folder}")
    assert result.returncode == 0, result.stderr[-3000:]
    return folder


@pytest.fixture
def run_dir(saved_run, tmp_path):
    folder = tmp_path / "run"
    shutil.copytree(saved_run, folder)  # copy2: the files' times too
    return folder


def snapshot(folder):
    """Each file's bytes and modification time; .hydra's bytes only (a refused resume of the CLI
    puts back the files of the run's record that it set aside, copies with new times)."""
    return {
        p.relative_to(folder): (p.read_bytes(), None if ".hydra" in p.parts else p.stat().st_mtime_ns)
        for p in folder.rglob("*")
        if p.is_file()
    }


def changed(before, folder) -> list:
    """The files that were there and are no longer, byte for byte, with their modification times."""
    after = snapshot(folder)
    return sorted(str(path) for path in before if after.get(path) != before[path])


def truncate(path, cut):
    with open(path, "r+b") as file:
        file.truncate(path.stat().st_size - cut)


def flip_byte(path, at):
    with open(path, "r+b") as file:
        file.seek(at)
        byte = file.read(1)[0]
        file.seek(at)
        file.write(bytes([byte ^ 0x01]))


CORRUPTIONS = {
    "deleted folder": (lambda rb: shutil.rmtree(rb), "replay_buffer/ is missing", "restore it"),
    "truncated observations": (
        lambda rb: truncate(rb / "storage" / "observation.memmap", 96),
        "replay_buffer/storage/observation.memmap is truncated: 11904 of the 12000 bytes the save wrote",
        "restore it",
    ),
    "deleted actions": (
        lambda rb: os.remove(rb / "storage" / "action.memmap"),
        "replay_buffer/storage/action.memmap is missing",
        "restore it",
    ),
    "garbage buffer.json": (
        lambda rb: (rb / "buffer.json").write_text("{not json"),
        "replay_buffer/buffer.json is not valid JSON",
        "restore it",
    ),
    "garbage storage meta": (
        lambda rb: (rb / "storage" / "meta.json").write_bytes(b"\x00\xff garbage"),
        "replay_buffer/storage/meta.json is not valid JSON",
        "restore it",
    ),
    "flipped byte": (
        lambda rb: flip_byte(rb / "storage" / "next" / "observation.memmap", 100),
        "replay_buffer/storage/next/observation.memmap has changed since the save: bytes 0-11999 do not match their checksum",
        "restore it",
    ),
    "extra file": (
        lambda rb: (rb / "storage" / "stray.memmap").write_bytes(b"\x00" * 16),
        "replay_buffer/storage/stray.memmap is not a file of the saved buffer",
        "remove it",
    ),
}


@pytest.mark.parametrize("fault", list(CORRUPTIONS))
def test_a_damaged_buffer_refuses_the_resume_in_one_line_and_changes_nothing(run_dir, fault):
    damage, what, fix = CORRUPTIONS[fault]
    damage(run_dir / BUFFER_DIR)
    before = snapshot(run_dir)
    with pytest.raises(RunFailed) as error:
        run(compose_cfg(*DDPG, "total_frames=450", f"resume={run_dir}"), str(run_dir))
    assert error.value.exit_code == 2
    assert str(error.value) == f"config error: resume = {run_dir}: {what} (the checkpoint saved 300 transitions); {fix}, {REFILL}"
    assert changed(before, run_dir) == []


def test_the_cli_refuses_a_flipped_byte_in_one_line_and_keeps_the_runs_record(run_dir):
    flip_byte(run_dir / BUFFER_DIR / "storage" / "action.memmap", 7)
    before = snapshot(run_dir)
    result = run_cli(*DDPG, "total_frames=450", f"resume={run_dir}")
    assert result.returncode == 2, result.stderr[-3000:]
    assert result.stderr.strip().splitlines() == [
        f"config error: resume = {run_dir}: replay_buffer/storage/action.memmap has changed since the save: "
        f"bytes 0-3999 do not match their checksum (the checkpoint saved 300 transitions); restore it, {REFILL}"
    ]
    assert changed(before, run_dir) == []  # checkpoints, logs, .hydra, status.json, the buffer


def test_refill_goes_on_with_an_empty_buffer_that_holds_only_new_transitions(run_dir, saved_run, caplog):
    os.remove(run_dir / BUFFER_DIR / "storage" / "action.memmap")
    with caplog.at_level(logging.WARNING, logger="pg_modules"):
        result = run(compose_cfg(*DDPG, "total_frames=450", "algo.buffer_on_resume=refill", f"resume={run_dir}"), str(run_dir))
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and r.name.startswith("pg_modules")]
    assert warnings == [
        f"resume = {run_dir}: replay_buffer/storage/action.memmap is missing (the checkpoint saved 300 transitions); "
        "algo.buffer_on_resume=refill: going on with an empty replay buffer, no updates until it holds "
        "algo.learning_starts (100) new transitions"
    ]
    # 100 frames refill the buffer to learning_starts before the updates go on: 200 + 50
    assert result["frames"] == 450 and result["updates"] == 250
    assert load_checkpoint(run_dir)["replay_buffer"]["write_count"] == 150
    new, old = TensorDictReplayBuffer(storage=LazyTensorStorage(1000)), TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    load_replay_buffer(new, run_dir / BUFFER_DIR)  # the broken copy was replaced by a whole, sound one
    load_replay_buffer(old, saved_run / BUFFER_DIR)
    assert len(new) == 150 and len(old) == 300
    new_rows = {tuple(row.tolist()) for row in new.storage[:150]["observation"]}
    assert not new_rows & {tuple(row.tolist()) for row in old.storage[:300]["observation"]}


def test_a_sound_buffer_loads_whatever_buffer_on_resume_says(run_dir, caplog):
    for mode in ("verify", "refill"):
        with caplog.at_level(logging.WARNING, logger="pg_modules"):
            trainer = OffPolicyTrainer(
                compose_cfg(*DDPG, "total_frames=450", f"algo.buffer_on_resume={mode}", f"resume={run_dir}"), run_dir
            )
        trainer.collector.shutdown()
        assert len(trainer.buffer) == 300 and trainer.buffer.write_count == 300 and trainer.buffer_saved_count == 300
        assert not [r for r in caplog.records if r.levelno >= logging.WARNING and r.name.startswith("pg_modules")]


def test_a_copy_saved_before_the_manifest_still_loads_with_its_lengths_checked(run_dir):
    meta_path = run_dir / BUFFER_DIR / "buffer.json"
    meta = json.loads(meta_path.read_text())
    meta = {key: meta[key] for key in ("capacity", "write_count", "cursor", "len")} | {"format": 1}
    meta_path.write_text(json.dumps(meta))
    trainer = OffPolicyTrainer(compose_cfg(*DDPG, "total_frames=450", f"resume={run_dir}"), run_dir)
    trainer.collector.shutdown()
    assert len(trainer.buffer) == 300
    truncate(run_dir / BUFFER_DIR / "storage" / "next" / "reward.memmap", 4)
    with pytest.raises(RunFailed) as error:
        run(compose_cfg(*DDPG, "total_frames=450", f"resume={run_dir}"), str(run_dir))
    assert error.value.exit_code == 2 and (
        ": replay_buffer/storage/next/reward.memmap is truncated: 3996 of the 4000 bytes its [1000, 1] torch.float32 tensor takes "
        "(the checkpoint saved 300 transitions); restore it, "
    ) in str(error.value)


def test_buffer_on_resume_takes_verify_or_refill():
    assert compose_cfg(*DDPG).algo.buffer_on_resume == "verify"
    with pytest.raises(ConfigError, match="algo.buffer_on_resume"):
        validate(compose_cfg(*DDPG, "algo.buffer_on_resume=maybe"))


def _buffer(capacity, values):
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))
    buffer.extend(TensorDict({"x": torch.as_tensor(values, dtype=torch.float32)}, [len(values)]))
    return buffer


def test_slots_a_killed_save_was_writing_are_left_out_and_the_rest_still_checked(tmp_path):
    """A kill in the middle of an incremental save: buffer.json (the last one) names the slots
    being written; their blocks go unchecked and their transitions are not loaded."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(8))  # 256 KiB rows: slots 0-3 and 4-7 in two checksum blocks
    buffer.extend(TensorDict({"x": torch.arange(10.0)[:, None].expand(10, 1 << 16)}, [10]))  # slots 0, 1 hold 8, 9
    folder = save_replay_buffer(buffer, tmp_path / "rb")
    meta = json.loads((folder / "buffer.json").read_text())
    (folder / "buffer.json").write_text(json.dumps({**meta, "writing": [[2, 4]]}))
    flip_byte(folder / "storage" / "x.memmap", 2 << 18)  # slot 2: half written
    loaded = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
    assert load_replay_buffer(loaded, folder, write_count=10) is False  # not slot for slot: the next save is whole
    assert loaded.storage[: len(loaded)]["x"][:, 0].tolist() == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    flip_byte(folder / "storage" / "x.memmap", 6 << 18)  # slot 6, which the save had not reached, is checked
    with pytest.raises(ReplayBufferError, match=r"^rb/storage/x.memmap has changed since the save: bytes 1048576-2097151 "):
        verify_replay_buffer(folder)


def test_a_copy_older_than_the_checkpoint_and_torchrls_dumps(tmp_path):
    folder = save_replay_buffer(_buffer(8, range(5)), tmp_path / "rb")
    with pytest.raises(ReplayBufferError, match=r"^rb/buffer.json records 5 transitions written, the checkpoint 7") as error:
        load_replay_buffer(TensorDictReplayBuffer(storage=LazyTensorStorage(8)), folder, write_count=7)
    assert error.value.fix == "restore the copy saved with this checkpoint"
    dumps = tmp_path / "dumps"
    _buffer(8, range(5)).dumps(dumps)  # the format of earlier checkpoints: sizes checked, no checksums
    loaded = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
    load_replay_buffer(loaded, dumps)
    assert loaded.storage[:5]["x"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    truncate(dumps / "storage" / "x.memmap", 4)
    with pytest.raises(ReplayBufferError, match=r"^dumps/storage/x.memmap is truncated: 28 of the 32 bytes"):
        load_replay_buffer(TensorDictReplayBuffer(storage=LazyTensorStorage(8)), dumps)
