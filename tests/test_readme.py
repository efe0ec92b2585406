"""The README's two fresh-machine commands stay true: CI runs exactly the test one."""

import re

from tests.helpers import ROOT


def test_ci_runs_the_readme_test_command():
    blocks = re.findall(r"```bash\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
    install_run, install_test = blocks[0].strip(), blocks[1].strip()
    assert install_run.endswith("python train.py") and install_test.endswith("pytest")
    ci_commands = [l for l in (ROOT / ".ci" / "run").read_text().splitlines() if l and not l.startswith(("#", "set ", "cd "))]
    assert ci_commands == [install_test]
