import copy
import tomllib

import pytest

from builder import config


@pytest.fixture
def default_dict():
    """The shipped paper-mesh case (node rows at |y|/l = 0, 0.25, ...) as a fresh, mutable dict."""
    with open(config.shipped_case("paper_wing_16"), "rb") as fh:
        return copy.deepcopy(tomllib.load(fh))
