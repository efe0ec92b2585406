"""The README and the docs pages stay true: the two fresh-machine commands are what CI runs and
what the package offers, every ``python train.py`` line of the pages is a command line the trainer
accepts, the option tables name exactly the configs' options, and every link and cited file exists."""

from __future__ import annotations

import importlib.metadata
import re
import shlex
import subprocess

import pytest

from tests.helpers import CONF, ROOT, run_cli

CI = ROOT / ".ci" / "run"
README = ROOT / "README.md"
#: the pages of the README and docs/ whose commands, tables and links these tests check
#: (docs/design.md is a log of design notes, appended to by many hands: its links are checked only)
PAGES = [README, *sorted(path for path in (ROOT / "docs").glob("*.md") if path.name != "design.md")]


def readme_blocks() -> list[str]:
    return [block.strip() for block in re.findall(r"```bash\n(.*?)\n```", README.read_text(), re.S)]


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def test_the_readme_opens_with_the_two_fresh_machine_commands():
    install_run, install_test = readme_blocks()[:2]
    assert install_run.startswith("pip install torch==2.13.0 ") and install_run.endswith("python train.py")
    assert install_test.startswith("pip install torch==2.13.0 ") and re.search(r"&& pytest( |$)", install_test)
    first_screen = README.read_text().split("\n---\n")[0]
    assert first_screen.count("```bash") == 2


def test_ci_runs_both_readme_commands_as_written():
    """``.ci/run``'s own ``readme_command`` (run here in bash) gives the README's blocks, and CI
    evaluates both, each after a fresh venv."""
    script = CI.read_text()
    function = re.search(r"^readme_command\(\) \{.*?^\}", script, re.M | re.S).group(0)
    for n, block in enumerate(readme_blocks()[:2], start=1):
        done = subprocess.run(
            ["bash", "-c", f"{function}\nPYTHON=python3; readme_command {n}"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        )
        assert done.stdout.strip() == block
    lines = [line.strip() for line in script.splitlines()]
    run_step, test_step = lines.index('eval "$(readme_command 1)"'), lines.index('eval "$(readme_command 2)"')
    assert lines[run_step - 1] == "fresh_venv run" and lines[test_step - 1] == "fresh_venv test"
    assert lines.index("mypy") < test_step  # lint, format and types before the tests


def test_the_test_command_installs_what_its_pytest_flags_need():
    """The second command's extra exists and brings pytest and pytest-xdist (its ``-n auto``)."""
    install_test = readme_blocks()[1]
    (extra,) = re.findall(r'-e "\.\[(\w+)\]"', install_test)
    requirements = importlib.metadata.requires("pg_modules") or []
    names = {
        _normalize(re.match(r"[A-Za-z0-9._-]+", requirement).group(0))
        for requirement in requirements
        if re.search(rf"""extra\s*==\s*["']{extra}["']""", requirement)
    }
    assert {"pytest", "pytest-xdist"} <= names, names
    assert "-n auto" in install_test


def test_the_run_command_is_the_default_reinforce_cartpole_run():
    """The first command's ``python train.py`` composes the default run the README describes
    (printed by Hydra's ``--cfg job``, which starts nothing)."""
    command = readme_blocks()[0].split("&&")[-1].split()
    assert command == ["python", "train.py"]
    done = run_cli("--cfg", "job", timeout=120)
    assert done.returncode == 0, done.stderr
    assert re.search(r"^algo:\n(?:  .*\n)*?  name: reinforce$", done.stdout, re.M), done.stdout
    assert re.search(r"^env:\n(?:  .*\n)*?  id: CartPole-v1$", done.stdout, re.M), done.stdout


def _train_commands() -> list[tuple[str, list[str]]]:
    """``(page: line, arguments)`` of every ``python train.py ...`` line of the pages' bash blocks."""
    commands = []
    for page in PAGES:
        for block in re.findall(r"```bash\n(.*?)\n```", page.read_text(), re.S):
            for line in block.splitlines():
                line = line.split(" #")[0].strip()
                found = re.search(r"python train\.py(.*)$", line)
                if found:
                    commands.append((f"{page.relative_to(ROOT)}: {line}", shlex.split(found.group(1))))
    return commands


TRAIN_COMMANDS = _train_commands()
#: each distinct command line once, named by its first page
DISTINCT_COMMANDS: dict[tuple[str, ...], str] = {}
for _name, _arguments in TRAIN_COMMANDS:
    DISTINCT_COMMANDS.setdefault(tuple(_arguments), _name)


@pytest.mark.parametrize("arguments", [list(arguments) for arguments in DISTINCT_COMMANDS], ids=list(DISTINCT_COMMANDS.values()))
def test_every_documented_train_command_is_accepted(arguments):
    """The check ``train.py`` makes before Hydra starts (unknown keys and options, bad values, each
    swept value) passes each documented command line; ``resume=`` names an example folder, and
    Hydra's ``--cfg job`` is Hydra's own flag, so both are left out."""
    from pg_modules.app.config import CONF_DIR
    from pg_modules.app.config.command_line import override_error

    argv = [argument for argument in arguments if not argument.startswith("resume=") and argument not in ("--cfg", "job")]
    assert override_error(argv, CONF_DIR) is None


def test_the_readme_and_the_guide_show_train_commands():
    pages = {name.split(":")[0] for name, _ in TRAIN_COMMANDS}
    assert {"README.md", "docs/guide.md", "docs/atari.md"} <= pages


def _table(text: str, header: str) -> list[str]:
    """The first column's `` `values` `` of the markdown table whose header row starts with ``header``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {header} |"))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append(line.split("|")[1].strip())
    return rows


def _options(group: str) -> set[str]:
    return {path.stem for path in (CONF / group).glob("*.yaml")}


@pytest.mark.parametrize("group", ["algo", "env"])
def test_the_readme_tables_name_exactly_the_configs_options(group):
    cells = _table(README.read_text(), f"`{group}=`")
    assert {re.fullmatch(r"`(\w+)`", cell).group(1) for cell in cells} == _options(group)


def test_the_guides_config_table_names_the_configs_options():
    """Each group row of docs/guide.md's table lists exactly that ``conf/`` group's options (the
    ``tuned/`` row and the launchers of Hydra's plugins: a selection)."""
    text = (ROOT / "docs" / "guide.md").read_text()
    lines = text.splitlines()
    start = lines.index("| group | options | what |")
    rows = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        group, options = (cell.strip() for cell in line.split("|")[1:3])
        rows[group.strip("`").rstrip("/")] = set(re.findall(r"`(\w+)`", options.split("(plus")[0]))
    groups = {path.name for path in CONF.iterdir() if path.is_dir() and not path.name.startswith("_")}
    assert set(rows) == groups - {"hydra"} | {"hydra/launcher"}
    for group, options in rows.items():
        if group == "tuned":
            assert options <= _options(group)
        else:
            assert options == _options(group), group


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _links(page) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", page.read_text())


@pytest.mark.parametrize("page", [*PAGES, ROOT / "docs" / "design.md"], ids=lambda page: str(page.relative_to(ROOT)))
def test_every_link_of_a_page_resolves(page):
    """Relative links and pictures name files that exist, and a ``#anchor`` a heading of its page."""
    broken = []
    for link in _links(page):
        if re.match(r"\w+://", link):
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            broken.append(link)
        elif anchor and anchor not in {_slug(h) for h in re.findall(r"^#+ (.*)$", path.read_text(), re.M)}:
            broken.append(link)
    assert broken == []


def test_the_readme_links_every_docs_page_and_picture():
    linked = {(README.parent / link.partition("#")[0]).resolve() for link in _links(README)}
    docs = ROOT / "docs"
    assert {path.resolve() for path in docs.glob("*.md")} <= linked
    assert len([path for path in docs.glob("*.png") if path.resolve() in linked]) >= 3


def test_every_cited_file_exists():
    """Each path of the package, the configs, the tests or the benchmarks a page names exists."""
    pattern = r"(?<![\w/.-])((?:pg_modules|conf|tests|benchmarks|docs)/[\w/.-]*\w\.(?:py|sh|yaml|md|png))"
    missing = [
        f"{page.relative_to(ROOT)}: {path}"
        for page in PAGES
        for path in re.findall(pattern, page.read_text())
        if not (ROOT / path).exists()
    ]
    assert missing == []
