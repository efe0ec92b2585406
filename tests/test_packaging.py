"""What a fresh machine sees: every third-party import of ``pg_modules`` is a declared dependency,
and the wheel (``conf/`` inside it) trains, reports and diagnoses without a checkout.

The import check reads the installed metadata (``importlib.metadata.requires("pg_modules")``,
which is ``pyproject.toml`` as pip saw it) and the code's ``import`` statements (``ast``), so a
package that is only here because another one pulled it in (scipy through optuna) is caught.
A wheel built here holds every module and config; the wheel test (``-m packaging``: it builds
a venv, ~2 min, run by ``.ci/run``) installs it and trains, reports and diagnoses from ``/``.
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from tests.helpers import ROOT

PACKAGE = ROOT / "pg_modules"
#: imports that only an optional feature makes, each inside the function of that feature, and the
#: extra of ``pyproject.toml`` that its missing-package message names
OPTIONAL_IMPORTS = {
    "tensorboard": "logging",  # logger=tensorboard
    "wandb": "logging",  # logger=wandb
    "imageio": "video",  # eval.video=true
    "imageio_ffmpeg": "video",
    "ray": "ray",  # collector=ray
}
#: import name -> distribution, for the ones that differ and may not be installed here
DISTRIBUTIONS = {"yaml": "pyyaml", "imageio_ffmpeg": "imageio-ffmpeg", "cv2": "opencv-python-headless"}


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def declared_requirements() -> dict[str | None, set[str]]:
    """The installed ``pg_modules``' requirements: extra (``None``: the base install) -> the
    normalized distribution names, with ``pg_modules[a,b]`` self-references expanded."""
    groups: dict[str | None, set[str]] = {}
    includes: dict[str | None, set[str]] = {}
    for requirement in importlib.metadata.requires("pg_modules") or []:
        name = re.match(r"[A-Za-z0-9._-]+", requirement).group(0)
        extra = re.search(r"""extra\s*==\s*["']([^"']+)["']""", requirement)
        group = extra.group(1) if extra else None
        if _normalize(name) == "pg-modules":
            included = re.search(r"\[([^\]]+)\]", requirement).group(1)
            includes.setdefault(group, set()).update(part.strip() for part in included.split(","))
        else:
            groups.setdefault(group, set()).add(_normalize(name))
    for group, extras in includes.items():
        for extra in extras:
            groups.setdefault(group, set()).update(groups.get(extra, set()))
    return groups


def _distribution(module: str) -> str:
    installed = importlib.metadata.packages_distributions().get(module)
    if installed:
        return _normalize(installed[0])
    return _normalize(DISTRIBUTIONS.get(module, module))


def third_party_imports() -> dict[str, dict[str, bool]]:
    """Top-level module -> {file: whether every import of it there is lazy}. Lazy: inside a
    function, or a module name handed to ``missing_package`` / ``import_module`` (an optional
    feature's check); eager: at module level, which the base install must satisfy."""
    found: dict[str, dict[str, bool]] = {}

    def add(module: str, path: Path, lazy: bool) -> None:
        top = module.split(".")[0]
        if top in sys.stdlib_module_names or top in ("pg_modules", "__future__"):
            return
        files = found.setdefault(top, {})
        files[str(path.relative_to(ROOT))] = files.get(str(path.relative_to(ROOT)), True) and lazy

    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        functions = [node for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))]
        inside = {id(child) for function in functions for child in ast.walk(function) if child is not function}
        type_checking = {
            id(child)
            for node in ast.walk(tree)
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for child in ast.walk(node)
        }
        for node in ast.walk(tree):
            if id(node) in type_checking:
                continue
            lazy = id(node) in inside
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, path, lazy)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                add(node.module, path, lazy)
            elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) in (
                "missing_package",
                "import_module",
            ):
                for argument in node.args:
                    if isinstance(argument, ast.Constant) and isinstance(argument.value, str) and "." not in argument.value:
                        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", argument.value):
                            add(argument.value, path, True)
    return found


def test_the_scan_sees_eager_lazy_and_named_imports():
    found = third_party_imports()
    assert found["torch"]["pg_modules/objectives/ppo.py"] is False  # a module-level import
    assert found["wandb"]["pg_modules/app/trainers/run_logger.py"] is True  # inside the logger's function
    assert found["ray"]["pg_modules/app/schemas/run.py"] is True  # missing_package("...", "ray", ...)
    assert "os" not in found and "pg_modules" not in found


def test_every_import_is_declared():
    groups = declared_requirements()
    base = groups[None]
    runtime_extras = {extra: names for extra, names in groups.items() if extra not in (None, "test", "lint", "bench")}
    problems = []
    for module, files in sorted(third_party_imports().items()):
        distribution = _distribution(module)
        eager = sorted(file for file, lazy in files.items() if not lazy)
        if distribution in base:
            continue
        if eager:
            problems.append(
                f"{module} ({distribution}) is imported at module level in {', '.join(eager)} but is not a base dependency"
            )
        elif module not in OPTIONAL_IMPORTS:
            problems.append(
                f"{module} ({distribution}) is imported lazily in {', '.join(sorted(files))} but is neither a base dependency nor in OPTIONAL_IMPORTS"
            )
        elif distribution not in runtime_extras.get(OPTIONAL_IMPORTS[module], set()):
            problems.append(f"{module} ({distribution}) is not in the [{OPTIONAL_IMPORTS[module]}] extra")
    assert problems == []


def test_the_test_extra_brings_every_runtime_extra_and_no_benchmark_package():
    groups = declared_requirements()
    assert {"sweeps", "logging", "video", "ray", "test", "bench", "lint"} <= set(groups)
    assert groups["test"] >= groups["sweeps"] | groups["logging"] | groups["video"]  # the README's test command
    assert "stable-baselines3" not in groups[None] | groups["test"]  # benchmark-only


def test_the_editable_install_finds_the_configs_in_the_checkout():
    """``conf/`` is the package ``pg_modules.conf``: the editable install maps it onto the
    checkout's folder; the wheel tests below check the built wheel."""
    from pg_modules.app.config import CONF_DIR

    assert CONF_DIR == ROOT / "conf"
    assert (CONF_DIR / "config.yaml").is_file()


def missing_from_wheel(names: list[str]) -> list[str]:
    """What a wheel with the files ``names`` lacks of the checkout's modules and configs (the
    configs as ``pg_modules/conf/``), and what it holds that is not the package's."""
    modules = {path.relative_to(ROOT).as_posix() for path in PACKAGE.rglob("*.py")}
    configs = {
        "pg_modules/" + path.relative_to(ROOT).as_posix() for ext in ("yaml", "py") for path in (ROOT / "conf").rglob(f"*.{ext}")
    }
    strays = [name for name in names if name.startswith(("tests/", "benchmarks/", "conf/", "train.py"))]
    return sorted((modules | configs) - set(names)) + strays


def _run(args, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run(args, capture_output=True, text=True, **kwargs)
    assert done.returncode == 0, (
        f"{' '.join(map(str, args))} exited {done.returncode}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return done


@pytest.mark.packaging
def test_the_wheel_trains_reports_and_diagnoses_outside_the_checkout(tmp_path):
    """Build the wheel, install it (not editable) into a brand-new venv with the README's torch
    pin, and run a 2,000-frame CartPole training, its report and a tiny diagnostics from ``/``."""
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)])
    (wheel,) = wheels.glob("pg_modules-*.whl")
    import zipfile

    assert missing_from_wheel(zipfile.ZipFile(wheel).namelist()) == []

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / "bin" / "python")
    _run([python, "-m", "pip", "install", "-q", "torch==2.13.0", str(wheel)], timeout=1200)

    env = {key: value for key, value in os.environ.items() if not key.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.update(OMP_NUM_THREADS="1")
    where = _run([python, "-c", "import pg_modules.app.config as c; print(c.__file__, c.CONF_DIR)"], cwd="/", env=env).stdout
    assert str(ROOT) not in where and "site-packages" in where  # the wheel's files, not the checkout's

    run_dir = tmp_path / "run"
    _run(
        [
            python,
            "-m",
            "pg_modules.app.train",
            "total_frames=2000",
            "eval.interval_frames=1000",
            "eval.episodes=2",
            f"hydra.run.dir={run_dir}",
        ],
        cwd="/",
        env=env,
        timeout=600,
    )
    assert '"status": "completed"' in (run_dir / "status.json").read_text()
    assert (run_dir / "checkpoint.pt").is_file() and (run_dir / "learning_curve.png").is_file()
    rows = (run_dir / "logs" / "scalars" / "eval" / "reward_mean.csv").read_text().split()
    assert rows and int(float(rows[-1].split(",")[0])) >= 2000

    report = tmp_path / "report"
    _run(
        [python, "-m", "pg_modules.app.report", str(run_dir), "--out", str(report), "--reps", "100"],
        cwd="/",
        env=env,
        timeout=300,
    )
    assert (report / "report.md").is_file() and (report / "curves.png").is_file()

    diagnostics = tmp_path / "diagnostics"
    _run(
        [
            python,
            "-m",
            "pg_modules.app.diagnostics",
            f"diagnostics.checkpoint={run_dir}",
            f"diagnostics.out={diagnostics}",
            "diagnostics.batches=4",
            "diagnostics.episodes_per_batch=2",
            "diagnostics.reference_episodes=40",
            "diagnostics.reference_chunks=2",
            "diagnostics.critic_episodes=20",
            "diagnostics.critic_steps=20",
            "diagnostics.num_envs=4",
            "diagnostics.lambdas=[0.9]",
            f"hydra.run.dir={tmp_path / 'diag_run'}",
        ],
        cwd="/",
        env=env,
        timeout=600,
    )
    assert (diagnostics / "gradient_variance.md").is_file()


def test_the_wheel_holds_every_module_and_config(tmp_path):
    """A wheel built (without build isolation: no network) from a copy of the package, its configs
    and ``pyproject.toml`` holds every module and config file; a subpackage missing from
    ``pyproject.toml``'s package list is missing here."""
    pytest.importorskip("setuptools")  # the build backend; CI's wheel test above builds it isolated
    source = tmp_path / "source"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(PACKAGE, source / "pg_modules", ignore=ignore)
    shutil.copytree(ROOT / "conf", source / "conf", ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    wheels = tmp_path / "wheels"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(source)],
        timeout=300,
    )
    (wheel,) = wheels.glob("pg_modules-*.whl")
    import zipfile

    assert missing_from_wheel(zipfile.ZipFile(wheel).namelist()) == []
