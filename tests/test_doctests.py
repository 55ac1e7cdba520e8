"""The docstring examples of each area run and hold."""

import doctest
import importlib
import pkgutil

import pytest


@pytest.mark.parametrize("area", ["events", "geometry", "metrics", "viz"])
def test_docstring_examples(area):
    package = importlib.import_module(f"hybridstereo.{area}")
    attempted = failed = 0
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
        attempted += result.attempted
        failed += result.failed
    assert attempted > 0 and failed == 0
