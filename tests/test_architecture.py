"""The package's shape: the library imports nothing of the application or of Hydra, and no two
modules import each other, directly or through others."""

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import pg_modules

PACKAGE = Path(pg_modules.__file__).parent
LIBRARY = ("pg_modules.advantages", "pg_modules.objectives", "pg_modules.modules", "pg_modules.envs")
APPLICATION_ONLY = ("omegaconf", "hydra", "pg_modules.app", "tests")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob("*.py") if "conf" not in path.relative_to(PACKAGE).parts}


def _under_type_checking(node: ast.AST, parents: dict) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and ast.unparse(node.test).endswith("TYPE_CHECKING"):
            return True
    return False


def imports_of(name: str, *, package_only: bool = True) -> set[str]:
    """The modules ``name`` imports anywhere in its code (module level or in a function), outside
    ``if TYPE_CHECKING:`` blocks: the package's own (``from package import submodule`` counts as the
    submodule), or with ``package_only=False`` every module named."""
    tree = ast.parse(MODULES[name].read_text())
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    found = set()
    for node in ast.walk(tree):
        if _under_type_checking(node, parents):
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            targets = [
                f"{node.module}.{alias.name}" if f"{node.module}.{alias.name}" in MODULES else node.module for alias in node.names
            ]
        else:
            continue
        found.update(target for target in targets if target != name and (target in MODULES or not package_only))
    return found


def test_no_import_circle():
    graph = {name: imports_of(name) for name in MODULES}
    state: dict[str, str] = {}
    stack: list[str] = []
    circles = []

    def visit(name):
        state[name] = "open"
        stack.append(name)
        for target in sorted(graph[name]):
            if state.get(target) == "open":
                circles.append(stack[stack.index(target) :] + [target])
            elif target not in state:
                visit(target)
        stack.pop()
        state[name] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name)
    assert not circles, "import circles:\n" + "\n".join(" -> ".join(circle) for circle in circles)


def test_the_walk_sees_function_level_imports():
    # the walk must see an import inside a function as well as one at the top of a module
    assert "pg_modules.app.builders.envs" in imports_of("pg_modules.app.schemas.env")


@pytest.mark.parametrize("library", LIBRARY)
def test_library_imports_no_application_code(library):
    names = sorted(name for name in MODULES if name == library or name.startswith(library + "."))
    code = (
        "import importlib, json, sys\n"
        f"for name in {names!r}: importlib.import_module(name)\n"
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('omegaconf', 'hydra', 'tests') "
        "or m.startswith('pg_modules.app'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=PACKAGE.parent.parent)
    assert json.loads(out.stdout.splitlines()[-1]) == []


@pytest.mark.parametrize("library", LIBRARY)
def test_library_code_names_no_application_module(library):
    # the same rule on the source, function-level imports included (they do not run on import)
    offenders = {
        name: sorted(target for target in imports_of(name, package_only=False) if target.startswith(APPLICATION_ONLY))
        for name in MODULES
        if name == library or name.startswith(library + ".")
    }
    assert {name: found for name, found in offenders.items() if found} == {}


def test_no_package_module_imports_the_tests():
    # docstring examples included: they run as doctests, from an installed wheel too
    offenders = [
        name
        for name, path in MODULES.items()
        if any(target.split(".")[0] == "tests" for target in imports_of(name, package_only=False))
        or re.search(r"(>>>|\.\.\.) +(from|import) tests\b", path.read_text())
    ]
    assert offenders == []
