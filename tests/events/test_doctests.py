"""The docstring examples of hybridstereo.events run and hold."""

import doctest
import importlib
import pkgutil

import hybridstereo.events as area


def test_docstring_examples():
    attempted = failed = 0
    for info in pkgutil.iter_modules(area.__path__):
        module = importlib.import_module(f"{area.__name__}.{info.name}")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
        attempted += result.attempted
        failed += result.failed
    assert attempted > 0 and failed == 0
