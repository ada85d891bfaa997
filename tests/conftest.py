import copy
import tomllib

import pytest

from builder import config


@pytest.fixture
def default_dict():
    """The shipped default case as a fresh, mutable dict."""
    with open(config.default_path(), "rb") as fh:
        return copy.deepcopy(tomllib.load(fh))
