"""A missing MuJoCo, ALE, ALE ROM or optional package gives one line naming what to install, not a
traceback. Each missing package is simulated with ``sys.modules[name] = None`` (its import then
fails as if it were not installed)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from pg_modules.app.builders.envs import env_requirement
from tests.helpers import ROOT, compose_cfg


def halted(module: str) -> str:
    """What :func:`~pg_modules.utils.missing_package` quotes for a blocked import."""
    return f"import of {module} halted; None in sys.modules"


MUJOCO = 'pip install "gymnasium[mujoco]"'


# ------------------------------------------------------------------ MuJoCo, Box2D
@pytest.mark.parametrize(
    ("env", "env_id"), [("inverted_pendulum", "InvertedPendulum-v5"), ("hopper", "Hopper-v5"), ("halfcheetah", "HalfCheetah-v5")]
)
def test_mujoco_envs_name_gymnasium_mujoco(monkeypatch, env, env_id):
    cfg = compose_cfg("algo=ddpg", f"env={env}").env
    assert env_requirement(cfg) is None
    monkeypatch.setitem(sys.modules, "mujoco", None)
    expected = f"env={env} ({env_id}) needs mujoco, which does not import ({halted('mujoco')}): {MUJOCO}"
    assert env_requirement(cfg) == expected
    assert env_requirement(OmegaConf.merge(cfg, {"backend": "gym_wrapper"})) == expected  # both gym backends
    # envs that need nothing beyond gymnasium are not held up by it
    assert env_requirement(compose_cfg("env=pendulum").env) is None
    assert env_requirement(compose_cfg("env=cartpole").env) is None


def test_box2d_envs_name_gymnasium_box2d(monkeypatch):
    monkeypatch.setitem(sys.modules, "Box2D", None)
    cfg = OmegaConf.create({"name": "lunar_lander", "backend": "gym", "id": "LunarLander-v3"})
    assert env_requirement(cfg) == (
        f'env=lunar_lander (LunarLander-v3) needs Box2D, which does not import ({halted("Box2D")}): pip install "gymnasium[box2d]"'
    )


def test_unknown_gym_ids_are_left_to_the_factory():
    assert env_requirement(OmegaConf.create({"backend": "gym", "id": "NoSuchEnv-v0"})) is None


# ------------------------------------------------------------------ ALE and its ROMs
@pytest.mark.parametrize(
    ("overrides", "name"),
    [(["env=pong"], "pong"), (["algo=ppo", "env=pong"], "pong"), (["env=atari", "env.game=Breakout"], "atari")],
)
def test_ale_envs_name_ale_py(monkeypatch, overrides, name):
    cfg = compose_cfg(*overrides).env
    assert env_requirement(cfg) is None
    monkeypatch.setitem(sys.modules, "ale_py", None)
    assert env_requirement(cfg) == f"env={name} needs ale_py, which does not import ({halted('ale_py')}): pip install ale-py"


def test_ale_ids_on_the_gym_backend_name_ale_py(monkeypatch):
    monkeypatch.setitem(sys.modules, "ale_py", None)
    cfg = OmegaConf.create({"backend": "gym", "id": "ALE/Breakout-v5"})
    assert (
        env_requirement(cfg)
        == f"env.id=ALE/Breakout-v5 needs ale_py, which does not import ({halted('ale_py')}): pip install ale-py"
    )


def test_a_missing_rom_names_the_game_and_that_ale_py_ships_it(monkeypatch, tmp_path):
    import ale_py.roms

    cfg = compose_cfg("env=atari", "env.game=Breakout").env
    # ale_py's own ROM folder without the file (a broken install)
    monkeypatch.setattr(ale_py.roms, "__file__", str(tmp_path / "roms" / "__init__.py"))
    assert env_requirement(cfg) == (
        f"env=atari: the ROM of the ALE game Breakout (breakout.bin) is missing from ale_py's ROM folder ({tmp_path / 'roms'}): "
        "ale-py >= 0.9 ships the ROMs of every game; reinstall it: pip install --force-reinstall ale-py"
    )
    # a ROM folder of one's own that lacks it (ale_py would raise FileNotFoundError)
    monkeypatch.setenv("ALE_ROMS_DIR", str(tmp_path))
    assert env_requirement(compose_cfg("env=pong").env) == (
        f"env=pong: the ROM of the ALE game Pong (pong.bin) is missing from ALE_ROMS_DIR={tmp_path} ({tmp_path}): "
        "ale-py >= 0.9 ships the ROMs of every game; unset ALE_ROMS_DIR or put the ROM there"
    )


def test_an_unknown_game_is_one_line_with_the_closest_names():
    from pg_modules.app.config import ConfigError
    from pg_modules.app.config.validation import validate

    assert env_requirement(compose_cfg("env=atari", "env.game=NoSuchGame").env) is None  # the game check reports it
    tail = (
        "Use its CamelCase name (Breakout, MontezumaRevenge, ALE/Breakout-v5) or ROM id (breakout, montezuma_revenge); "
        'the ROM ids: python -c "import ale_py.roms; print(ale_py.roms.get_all_rom_ids())"'
    )
    for game, close in (
        ("NoSuchGame", "LostLuggage, NameThisGame or Darkchambers"),
        ("Breakuot", "Breakout"),
        ("SpaceInvader", "SpaceInvaders or SpaceWar"),
    ):
        with pytest.raises(ConfigError) as error:
            validate(compose_cfg("env=atari", f"env.game={game}"))
        assert str(error.value) == f"env.game = {game!r}: is not an ALE game: did you mean {close}? {tail}"


# ------------------------------------------------------------------ the validator's call
def _validator_calls_env_requirement() -> bool:
    import importlib
    import inspect

    for name in ("pg_modules.app.config", "pg_modules.app.schemas.env"):
        try:
            if "env_requirement" in inspect.getsource(importlib.import_module(name)):
                return True
        except ImportError:
            pass
    return False


needs_the_hook = pytest.mark.skipif(
    not _validator_calls_env_requirement(), reason="the config validator does not call env_requirement yet"
)


@needs_the_hook
@pytest.mark.parametrize(
    ("module", "overrides"),
    [("mujoco", ["env=hopper", "algo=ddpg"]), ("ale_py", ["env=atari", "algo=ppo"]), ("ale_py", ["env=pong", "algo=ppo"])],
)
def test_the_validator_reports_them(monkeypatch, module, overrides):
    from pg_modules.app.config import ConfigError
    from pg_modules.app.config.validation import validate

    cfg = compose_cfg(*overrides)
    monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ConfigError, match=f"^env={overrides[0][4:]} .*needs {module}, which does not import"):
        validate(cfg)


def block_and_train(modules: list[str], *overrides: str) -> subprocess.CompletedProcess:
    """``train.py`` in a fresh process where ``modules`` do not import."""
    code = (
        f"import runpy, sys; sys.modules.update(dict.fromkeys({modules!r})); "
        f"sys.argv = ['train.py', *{list(overrides)!r}]; runpy.run_path({str(ROOT / 'train.py')!r}, run_name='__main__')"
    )
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


@needs_the_hook
def test_train_py_without_mujoco_is_one_line(tmp_path):
    result = block_and_train(["mujoco"], "algo=ddpg", "env=hopper", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"config error: env=hopper (Hopper-v5) needs mujoco, which does not import ({halted('mujoco')}): {MUJOCO}"
    ]


# ------------------------------------------------------------------ loggers, video, Ray
@pytest.mark.parametrize("backend", ["tensorboard", "wandb"])
def test_logger_packages(monkeypatch, backend):
    from pg_modules.app.trainers.run_logger import logger_requirement

    monkeypatch.setitem(sys.modules, backend, None)
    assert logger_requirement(backend) == (
        f"the {backend} logger needs {backend}, which does not import ({halted(backend)}): pip install {backend}"
    )


@pytest.mark.parametrize("module", ["imageio", "imageio_ffmpeg"])
def test_video_packages(monkeypatch, module):
    from pg_modules.app.video import video_requirement

    monkeypatch.setitem(sys.modules, module, None)
    assert video_requirement() == (
        f"eval.video needs {module}, which does not import ({halted(module)}): pip install imageio imageio-ffmpeg"
    )


def test_ray_collector(monkeypatch):
    from pg_modules.app.config import ConfigError
    from pg_modules.app.config.validation import validate

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigError) as error:
        validate(compose_cfg("collector=ray"))
    assert str(error.value) == f'collector=ray needs ray, which does not import ({halted("ray")}): pip install "ray[default]"'


# ------------------------------------------------------------------ SB3 in the benchmarks
@pytest.mark.parametrize(
    ("script", "module", "skip"),
    [
        ("a2c_cartpole_sb3", "stable_baselines3", ""),
        ("atari_sb3", "stable_baselines3", " (or run with --skip-sb3)"),
        ("atari_sb3", "cv2", " (or run with --skip-sb3)"),  # SB3's AtariWrapper
        ("ddpg_speed", "stable_baselines3", " (or run with --skip-sb3)"),
    ],
)
def test_sb3_benchmarks_name_the_bench_extra(monkeypatch, script, module, skip):
    import importlib
    import importlib.util

    if module != "stable_baselines3" and importlib.util.find_spec("stable_baselines3") is None:
        # the script checks SB3 first: its own message comes before the one under test
        pytest.skip(f"the {module} check comes after stable_baselines3's, which is not installed (the bench extra)")
    bench = importlib.import_module(f"benchmarks.{script}")
    monkeypatch.setitem(sys.modules, module, None)
    monkeypatch.setattr(sys, "argv", [f"{script}.py"])
    with pytest.raises(SystemExit) as error:
        bench.main()  # exits before any run
    assert error.value.code == (
        f'benchmarks/{script}.py needs {module}, which does not import ({halted(module)}): pip install -e ".[bench]"{skip}'
    )


# ------------------------------------------------------------------ Hydra launcher plugins
def test_a_missing_launcher_plugin_is_hydras_one_message():
    """Without the plugin (``hydra-joblib-launcher``) its config option does not exist: Hydra says so
    and lists the launchers it has; no traceback. (With the plugin installed but ``joblib``
    itself missing, the launcher's own import fails at launch, with a traceback.)"""
    result = block_and_train(["hydra_plugins.hydra_joblib_launcher"], "-m", "hydra/launcher=joblib", "total_frames=10")
    assert result.returncode == 1
    assert result.stderr.startswith(
        "In 'hydra/config': Could not find 'hydra/launcher/joblib'\n\nAvailable options in 'hydra/launcher':\n"
    )
    assert "\tbasic\n" in result.stderr and "\tslurm\n" in result.stderr and "Traceback" not in result.stderr
