"""logger=tensorboard and logger=wandb (offline) beside the CSV logs: tiny real CartPole runs, the
event files and the offline wandb run read back and compared with the CSV values."""

from __future__ import annotations

import json
import os
import struct
import sys

import numpy as np
import pytest
from hydra.errors import ConfigCompositionException

from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.app.schemas.run import check_logger
from pg_modules.app.trainers import trainer_class
from pg_modules.app.trainers.run_logger import RunLogger
from tests.helpers import compose_cfg

TINY_CARTPOLE = [
    "total_frames=1000",
    "eval.interval_frames=500",
    "eval.episodes=2",
    "eval.max_steps=50",
    "collector.episodes_per_batch=4",
    "collector.frames_per_batch=128",
    "checkpoint.interval_frames=0",
    "env.num_envs=4",
    "logger.progress_bar=false",
    "logger.interval_frames=0",
]


def csv_scalars(run_dir, name):
    return np.loadtxt(run_dir / "logs" / "scalars" / f"{name}.csv", delimiter=",", ndmin=2)


def train(tmp_path, *overrides):
    cfg = compose_cfg(*TINY_CARTPOLE, *overrides)
    validate(cfg)
    return trainer_class(cfg.algo.name)(cfg, tmp_path).train()


def test_tensorboard_event_files_hold_the_csv_scalars(tmp_path):
    event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    result = train(tmp_path, "logger=tensorboard")
    events = list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    assert events, "no TensorBoard event file in <run>/tensorboard/"
    accumulator = event_accumulator.EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"scalars": 0})
    accumulator.Reload()
    for name in ("train/episode_reward", "train/loss_actor", "train/fps", "eval/reward_mean"):
        csv = csv_scalars(tmp_path, name)  # the CSV logs are still written
        tb = np.array([(event.step, event.value) for event in accumulator.Scalars(name)])
        np.testing.assert_array_equal(tb[:, 0], csv[:, 0])
        np.testing.assert_allclose(tb[:, 1], csv[:, 1], rtol=1e-6)  # TensorBoard stores float32
    assert accumulator.Scalars("eval/reward_mean")[-1].step == result["frames"]
    assert "config/text_summary" in accumulator.Tags()["tensors"]


def wandb_records(path):
    """The records of an offline wandb run file (``run-<id>.wandb``): a ``:W&B`` header, then
    LevelDB log blocks of 32 KiB whose chunks (7-byte headers: crc, length, type) carry
    protobuf ``Record`` messages."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    position, block, pending = 7, 32768, b""
    while position + 7 <= len(data):
        left = block - position % block
        _, length, kind = struct.unpack("<IHB", data[position : position + 7])
        if left < 7 or (length == 0 and kind == 0):  # block padding
            position += left
            continue
        pending += data[position + 7 : position + 7 + length]
        position += 7 + length
        if kind in (1, 4):  # a full record, or the last chunk of one
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def test_wandb_offline_run_holds_the_csv_history(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    for variable in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):  # nothing outside tmp_path
        monkeypatch.setenv(variable, str(tmp_path / "wandb_home"))
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    run_dir = tmp_path / "run"
    result = train(run_dir, "logger=wandb", "logger.project=pg-tests")
    runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 1, list((run_dir / "wandb").iterdir())
    run_id = (run_dir / "wandb" / "run_id").read_text().strip()
    records = list(wandb_records(runs[0] / f"run-{run_id}.wandb"))
    kinds = [record.WhichOneof("record_type") for record in records]
    assert "exit" in kinds, "the run was finished"
    run = next(record.run for record in records if record.WhichOneof("record_type") == "run")
    assert run.project == "pg-tests" and run.run_id == run_id
    config = {item.key: json.loads(item.value_json) for item in run.config.update}
    assert config["algo"]["name"] == "reinforce" and config["total_frames"] == 1000
    history = [
        {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in record.history.item}
        for record in records
        if record.WhichOneof("record_type") == "history"
    ]
    for name, step in (("train/episode_reward", "train/step"), ("eval/reward_mean", "eval/step")):
        rows = np.array([(row[step], row[name]) for row in history if name in row])
        np.testing.assert_allclose(rows, csv_scalars(run_dir, name))  # the CSV logs are still written
    assert history[-1]["eval/step"] == result["frames"]
    assert "WANDB_MODE" not in os.environ, "TorchRL's offline switch is not left behind"


@pytest.mark.parametrize("backend", ["tensorboard", "wandb"])
def test_a_missing_backend_package_names_what_to_pip_install(backend, monkeypatch):
    monkeypatch.setitem(sys.modules, backend, None)  # `import <backend>` now raises ImportError
    cfg = compose_cfg(f"logger={backend}")
    with pytest.raises(ConfigError) as error:
        check_logger(cfg)
    message = str(error.value)
    assert message.startswith(f"logger.name = '{backend}': ") and message.endswith(f"pip install {backend}")
    assert "\n" not in message
    with pytest.raises(ImportError, match=f"pip install {backend}"):
        RunLogger("unused", 10, progress_bar=False, backend=backend)


def test_unknown_backends_are_refused_with_the_allowed_values():
    with pytest.raises(ConfigCompositionException) as error:
        compose_cfg("logger=mlflow")
    assert all(option in str(error.value) for option in ("csv", "tensorboard", "wandb"))
    with pytest.raises(ConfigError, match=r"^logger.name = 'mlflow': must be one of csv, tensorboard, wandb$"):
        validate(compose_cfg("logger.name=mlflow"))
    with pytest.raises(ConfigError, match=r"^logger.mode = 'cloud': must be one of offline, online$"):
        validate(compose_cfg("logger=wandb", "logger.mode=cloud"))


def test_the_logger_group_keeps_progress_bar_and_interval_frames():
    cfg = compose_cfg("logger=tensorboard", "logger.progress_bar=false", "logger.interval_frames=0")
    assert dict(cfg.logger) == {"name": "tensorboard", "progress_bar": False, "interval_frames": 0}
    assert compose_cfg().logger.name == "csv"
    validate(cfg)


def test_wandb_keeps_a_copy_of_each_eval_video(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    pytest.importorskip("imageio_ffmpeg")
    from pg_modules.app.video import write_mp4

    for variable in ("WANDB_CACHE_DIR", "WANDB_CONFIG_DIR", "WANDB_DATA_DIR"):
        monkeypatch.setenv(variable, str(tmp_path / "wandb_home"))
    video = write_mp4([np.full((16, 16, 3), 40 * i, dtype=np.uint8) for i in range(4)], tmp_path / "eval_10.mp4", fps=4)
    logger = RunLogger(tmp_path / "run", 100, progress_bar=False, backend="wandb")
    logger.log({"eval/reward_mean": 1.0}, 10)
    logger.log_video(video, 10)
    logger.close()
    copies = list((tmp_path / "run" / "wandb").glob("offline-run-*/files/media/videos/eval/video_*.mp4"))
    assert len(copies) == 1 and copies[0].read_bytes() == video.read_bytes()
