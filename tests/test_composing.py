"""docs/composing.md runs as written, and the public API lists stay complete.

Every ```python block of the guide runs in a fresh namespace (its own ``assert``s check
what it shows); every ``pg_modules.*`` and ``torchrl.*`` name the guide cites exists; the
install note states the torch range the installed package requires and the README's pin; ``pg_modules.__all__`` and each
subpackage's ``__all__`` name only real objects, and the top level re-exports each
subpackage's main classes without importing torch.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import subprocess
import sys
import warnings

import pytest
import torch

import pg_modules
from tests.helpers import ROOT

GUIDE = ROOT / "docs" / "composing.md"


def _section(title: str) -> str:
    """The text of the guide's ``## <n>. <title>`` section, found by its title."""
    text = GUIDE.read_text()
    start = re.search(rf"^## \d+\. {re.escape(title)}$", text, re.M)
    assert start, title
    end = re.search(r"^## ", text[start.end() :], re.M)
    return text[start.end() : start.end() + end.start()] if end else text[start.end() :]


def _blocks() -> list[tuple[str, str]]:
    """``(id, source)`` of each ```python block: the id is its section's title and the block's
    place in that section (``"Our loss in TorchRL's Trainer-2"``: that section's second block)."""
    blocks, section, count = [], "intro", 0
    for match in re.finditer(r"^## \d+\. ([^\n]*)$|^```python\n(.*?)^```$", GUIDE.read_text(), re.M | re.S):
        if match.group(1) is not None:
            section, count = match.group(1), 0
        else:
            count += 1
            blocks.append((f"{section}-{count}", match.group(2)))
    return blocks


BLOCKS = _blocks()


def test_every_how_to_section_has_examples_to_run():
    """Each section that shows how to use a piece holds examples (run below); the names table and
    the install note hold none."""
    titles = re.findall(r"^## \d+\. (.*)$", GUIDE.read_text(), re.M)
    with_examples = {block_id.rsplit("-", 1)[0] for block_id, _ in BLOCKS}
    assert with_examples == set(titles) - {"Our names against TorchRL's", "Installing beside another project's torch"}


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("source", [source for _, source in BLOCKS], ids=[block_id for block_id, _ in BLOCKS])
def test_example_runs(source):
    threads = torch.get_num_threads()
    try:
        exec(compile(source, f"{GUIDE.name}:example", "exec"), {"__name__": "__composing__"})
    finally:
        torch.set_num_threads(threads)


def _resolve(dotted: str):
    """The object a dotted name (``torchrl.objectives.value.GAE``) names: the longest importable
    module prefix, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(dotted)


def test_every_cited_name_exists():
    names = sorted(set(re.findall(r"`((?:pg_modules|torchrl)(?:\.\w+)+)`", GUIDE.read_text())))
    assert len(names) > 40
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        missing = []
        for name in names:
            try:
                _resolve(name)
            except (ImportError, AttributeError):
                missing.append(name)
    assert not missing, missing


def test_table_rows_cover_the_losses_and_estimators():
    """Each loss and estimator class of the two subpackages has its row in the names table."""
    from torchrl.objectives import LossModule
    from torchrl.objectives.value import ValueEstimatorBase

    import pg_modules.advantages as advantages
    import pg_modules.objectives as objectives

    table = _section("Our names against TorchRL's")
    rows = set(re.findall(r"^\| `pg_modules\.\w+\.(\w+)`", table, re.M))
    # by class name: an alias (DDPGLoss, TD0Estimator, ...) is covered by its class's row
    losses = {
        v.__name__ for n in objectives.__all__ if isinstance(v := getattr(objectives, n), type) and issubclass(v, LossModule)
    }
    estimators = {
        v.__name__
        for n in advantages.__all__
        if isinstance(v := getattr(advantages, n), type) and issubclass(v, ValueEstimatorBase)
    }
    assert (losses - {"PolicyGradientLoss"}) | estimators <= rows


def test_the_install_note_states_the_installed_torch_range_and_the_readme_pin():
    """The installed package requires a torch range, not a pin (it installs beside another
    project's torch), and the install note names that range and the README's fresh-machine pin."""
    requirements = [r for r in importlib.metadata.requires("pg_modules") or [] if "extra ==" not in r]
    (torch_requirement,) = [r for r in requirements if re.match(r"torch(?![\w-])", r)]
    assert re.fullmatch(r"torch>=[\d.]+", torch_requirement)  # a range: pg_modules installs beside another project's torch
    readme_pin = re.search(r"torch==([\d.]+)", (ROOT / "README.md").read_text()).group(0)
    note = _section("Installing beside another project's torch")
    assert f"`{torch_requirement}`" in note and f"`{readme_pin}`" in note


# ------------------------------------------------------------------------------ public API
SUBPACKAGES = ("advantages", "objectives", "modules", "envs")


@pytest.mark.parametrize("name", SUBPACKAGES)
def test_subpackage_all_names_exist(name):
    package = importlib.import_module(f"pg_modules.{name}")
    assert len(set(package.__all__)) == len(package.__all__), "duplicates"
    assert [n for n in package.__all__ if not hasattr(package, n)] == []
    # whatever a submodule declares public and the package imports is listed too
    imported = {n for n, v in vars(package).items() if not n.startswith("_") and not isinstance(v, type(sys))}
    declared = set()
    for module in {v for v in vars(package).values() if isinstance(v, type(sys)) and v.__name__.startswith("pg_modules.")}:
        declared |= set(getattr(module, "__all__", ()))
    assert sorted((imported & declared) - set(package.__all__)) == []


def _main_names(name: str) -> set[str]:
    """The names ``pg_modules.__all__`` must re-export from subpackage ``name``: its losses,
    estimators, target updater, head and critic builders, envs."""
    from torchrl.envs import EnvBase
    from torchrl.objectives import LossModule
    from torchrl.objectives.utils import TargetNetUpdater
    from torchrl.objectives.value import ValueEstimatorBase

    package = importlib.import_module(f"pg_modules.{name}")
    main = set()
    for n in package.__all__:
        value = getattr(package, n)
        if isinstance(value, type):
            if name == "objectives" and issubclass(value, (LossModule, TargetNetUpdater)) and n != "PolicyGradientLoss":
                main.add(n)
            if name == "advantages" and issubclass(value, ValueEstimatorBase):
                main.add(n)
            if name == "envs" and issubclass(value, EnvBase):
                main.add(n)
        elif callable(value) and (
            (name == "modules" and n.endswith(("_actor", "_critic"))) or (name == "objectives" and n == "total_loss")
        ):
            main.add(n)
    return main


@pytest.mark.parametrize("name", SUBPACKAGES)
def test_top_level_reexports_main_names(name):
    package = importlib.import_module(f"pg_modules.{name}")
    main = _main_names(name)
    assert main and main <= set(pg_modules.__all__), sorted(main - set(pg_modules.__all__))
    assert name in pg_modules.__all__ and getattr(pg_modules, name) is package
    for n in main:
        assert getattr(pg_modules, n) is getattr(package, n)


def test_top_level_all_names_exist():
    assert len(set(pg_modules.__all__)) == len(pg_modules.__all__)
    assert [n for n in pg_modules.__all__ if not hasattr(pg_modules, n)] == []
    assert set(pg_modules.__all__) <= set(dir(pg_modules))
    with pytest.raises(AttributeError):
        pg_modules.not_a_name  # noqa: B018


def test_import_is_lazy():
    """``import pg_modules`` loads no torch, TorchRL or Hydra: the names load on first use."""
    code = "import sys, pg_modules; print(sorted(m for m in ('torch', 'torchrl', 'hydra') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "[]"
