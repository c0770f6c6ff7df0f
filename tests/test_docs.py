"""The documentation's examples run: module doctests and the README's Python snippets."""

from __future__ import annotations

import doctest
import importlib
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
MODULES_WITH_EXAMPLES = ["ladips.policy.mixture", "ladips.learners.base"]


@pytest.mark.parametrize("name", MODULES_WITH_EXAMPLES)
def test_doctests(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_readme_python_snippets_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)
    runnable = [b for b in blocks if "import ladips" in b]
    assert runnable, "the README has no runnable example"
    for block in runnable:
        # the same code at a smaller budget: 2 iterations instead of the example's 100
        code = block.replace("range(100)", "range(2)").replace("n_iterations=100", "n_iterations=2")
        exec(compile(code, str(README), "exec"), {})
