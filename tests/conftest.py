import copy
import tomllib

import pytest

from builder import config


@pytest.fixture
def default_dict():
    """The shipped paper-mesh case (node rows at |y|/l = 0, 0.25, ...) as a fresh, mutable dict."""
    with open(config.shipped_case("paper_wing_16"), "rb") as fh:
        return copy.deepcopy(tomllib.load(fh))


@pytest.fixture(scope="session", autouse=True)
def binary_cache(tmp_path_factory):
    """The native FMUs' binary cache of this test run (builder.export._binary_cache):
    a fresh folder, so that the first build of a run compiles and no user's cache is used
    or written (subprocesses inherit the variable)."""
    import os
    path = tmp_path_factory.mktemp("binary_cache")
    old = os.environ.get("SMARTWING_CACHE")
    os.environ["SMARTWING_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("SMARTWING_CACHE", None)
    else:
        os.environ["SMARTWING_CACHE"] = old
