import logging

import pytest
import torch

logging.getLogger("torchrl").setLevel(logging.WARNING)


@pytest.fixture(autouse=True, scope="session")
def _precision_cache(tmp_path_factory):
    """precision=auto's timings go to a cache of the test session's own, never the user's."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("PG_MODULES_CACHE", str(tmp_path_factory.mktemp("pg_modules_cache")))
        yield


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
