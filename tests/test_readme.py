"""The README's two fresh-machine commands stay true: CI runs exactly those two, each in a new venv."""

import re
import subprocess

from tests.helpers import ROOT

CI = ROOT / ".ci" / "run"


def readme_blocks() -> list[str]:
    return [block.strip() for block in re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)]


def test_the_first_screen_gives_the_two_commands():
    install_run, install_test = readme_blocks()[:2]
    assert install_run.startswith("pip install torch==2.13.0 ") and install_run.endswith("python train.py")
    assert install_test.startswith("pip install torch==2.13.0 ") and re.search(r"&& pytest( |$)", install_test)
    first_screen = (ROOT / "README.md").read_text().split("\n---\n")[0]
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
