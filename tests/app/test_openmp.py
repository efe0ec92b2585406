"""pg_modules.app.openmp: train.py caps the spin-wait of torch's idle OpenMP threads, as libgomp reads it."""

import os
import subprocess
import sys

import pytest

from pg_modules.app.openmp import SPIN_COUNT, WAIT_VARIABLES, limit_openmp_spin, openmp_note
from tests.helpers import ROOT


def _libgomp_settings(**variables: str) -> tuple[str, str]:
    """What libgomp itself read in a fresh process that imports train.py's module (its
    ``OMP_DISPLAY_ENV`` listing), and the process's ``GOMP_SPINCOUNT`` afterwards."""
    env = {k: v for k, v in os.environ.items() if k not in WAIT_VARIABLES}
    env.update(OMP_DISPLAY_ENV="VERBOSE", **variables)
    code = "import os, pg_modules.app.train; print(os.environ.get('GOMP_SPINCOUNT'))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    read = next(line.strip() for line in out.stderr.splitlines() if line.strip().startswith("GOMP_SPINCOUNT"))
    return read, out.stdout.strip()


def test_train_py_sets_the_spin_count_before_torch_loads_libgomp():
    assert _libgomp_settings() == (f"GOMP_SPINCOUNT = '{SPIN_COUNT}'", str(SPIN_COUNT))


@pytest.mark.parametrize("variables", [{"GOMP_SPINCOUNT": "123"}, {"OMP_WAIT_POLICY": "ACTIVE"}])
def test_a_users_own_wait_settings_are_left_as_they_are(variables):
    read, spin_count = _libgomp_settings(**variables)
    assert spin_count == variables.get("GOMP_SPINCOUNT", "None")
    assert read != f"GOMP_SPINCOUNT = '{SPIN_COUNT}'"  # ACTIVE: libgomp's own count for it


def test_too_late_once_torch_is_loaded(monkeypatch):
    import torch  # noqa: F401  (loaded already in a test process: libgomp has read its settings)

    for name in WAIT_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert limit_openmp_spin() is False and "GOMP_SPINCOUNT" not in os.environ
    assert openmp_note() == "OpenMP wait: libgomp's default"
    monkeypatch.setenv("GOMP_SPINCOUNT", "3000")
    assert openmp_note() == "OpenMP wait: GOMP_SPINCOUNT=3000"
