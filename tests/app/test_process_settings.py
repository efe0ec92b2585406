"""pg_modules.app.process_settings: what train.py sets before torch loads, as libgomp and glibc's malloc see it."""

import os
import subprocess
import sys

import pytest

from pg_modules.app.process_settings import (
    SETTING_VARIABLES,
    SPIN_COUNT,
    WAIT_VARIABLES,
    limit_openmp_spin,
    process_note,
)
from tests.helpers import ROOT


def _fresh_process(code: str, *args: str, **variables: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in SETTING_VARIABLES}
    env.update(variables)
    cmd = [sys.executable, "-c", code, *args]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=True)


def _libgomp_settings(**variables: str) -> tuple[str, str]:
    """What libgomp itself read in a fresh process that imports train.py's module (its
    ``OMP_DISPLAY_ENV`` listing), and the process's ``GOMP_SPINCOUNT`` afterwards."""
    code = "import os, pg_modules.app.train; print(os.environ.get('GOMP_SPINCOUNT'))"
    out = _fresh_process(code, OMP_DISPLAY_ENV="VERBOSE", **variables)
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
    assert process_note().startswith("OpenMP wait: libgomp's default; malloc: ")
    monkeypatch.setenv("GOMP_SPINCOUNT", "3000")
    assert process_note().startswith("OpenMP wait: GOMP_SPINCOUNT=3000; malloc: ")


#: allocates, fills and frees a block of 24 MiB (malloc's own, through ctypes), then prints
#: the free bytes malloc's heap holds (glibc's mallinfo2) and the run log's note
FREED_BLOCKS = """
import ctypes, sys
from pg_modules.app.process_settings import keep_freed_memory, process_note
if sys.argv[1] == 'keep':
    keep_freed_memory()
libc = ctypes.CDLL('libc.so.6')
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
block = libc.malloc(24 << 20)
ctypes.memset(block, 1, 24 << 20)
libc.free(block)
class Info(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ('arena', 'ordblks', 'smblks', 'hblks', 'hblkhd', 'usmblks', 'fsmblks', 'uordblks', 'fordblks', 'keepcost')]
libc.mallinfo2.restype = Info
print(libc.mallinfo2().fordblks, process_note())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_blocks_stay_in_the_heap_once_the_thresholds_are_raised():
    """The same block freed in fresh processes: returned to the system under glibc's thresholds,
    kept in the heap for the next allocation once :func:`keep_freed_memory` ran; a threshold set
    in the environment is the user's, and nothing is changed."""

    def freed(mode: str, **variables: str) -> tuple[int, str]:
        free_bytes, note = _fresh_process(FREED_BLOCKS, mode, **variables).stdout.strip().split(" ", 1)
        return int(free_bytes), note

    default_free, default_note = freed("default")
    kept_free, kept_note = freed("keep")
    user_free, user_note = freed("keep", MALLOC_TRIM_THRESHOLD_="131072")
    assert default_free < 8 << 20 and default_note.endswith("malloc: glibc's thresholds")
    assert kept_free >= 24 << 20
    assert kept_note.endswith("malloc: freed memory kept (mmap threshold 32 MiB, trim threshold 1024 MiB)")
    assert user_free < 8 << 20 and user_note.endswith("malloc: the environment's thresholds")
