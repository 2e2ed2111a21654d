"""The public names of rpc's face document themselves (numpydoc sections, an example), and the
examples that run without the rig run and give what they say."""

from __future__ import annotations

import doctest
import inspect

import pytest

import rpc

FACE = [n for n in rpc.__all__ if n != "__version__"]


@pytest.mark.parametrize("name", FACE)
def test_face_name_has_numpydoc_sections_and_an_example(name):
    obj = getattr(rpc, name)
    doc = inspect.getdoc(obj) or ""
    assert "Examples" in doc, f"{name}: no Examples section"
    if inspect.isclass(obj) and not issubclass(obj, BaseException):
        assert "Attributes" in doc or "Parameters" in doc, f"{name}: no Attributes section"
    elif inspect.isfunction(obj):
        assert "Parameters" in doc and "Returns" in doc, f"{name}: no Parameters/Returns"


@pytest.mark.parametrize("name", FACE)
def test_face_examples_run(name):
    obj = getattr(rpc, name)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    for test in doctest.DocTestFinder(recurse=False).find(obj, name):
        result = runner.run(test)
        assert result.failed == 0, f"{name}: {result.failed} example(s) failed"
