"""The docstring examples of the recipes' modules run (the package's run through pytest's --doctest-modules)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

RECIPES = Path(__file__).resolve().parent.parent / "recipes"
WITH_EXAMPLES = sorted(path.stem for path in RECIPES.glob("*.py") if ">>>" in path.read_text(encoding="utf-8"))


def test_the_recipes_have_examples():
    assert {"utils_common", "utils_sac", "variants"} <= set(WITH_EXAMPLES)


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples_run(name, monkeypatch):
    monkeypatch.syspath_prepend(str(RECIPES))
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
