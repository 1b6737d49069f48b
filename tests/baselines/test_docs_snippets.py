"""The README's TorchRL snippet runs and its assertions on the rollout hold (skipped where the
optional `torchrl` extra is not installed)."""

import importlib.util
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"


def _snippet(marker: str) -> str:
    text = README.read_text()
    m = re.search(re.escape(marker) + r"\s*```python\n(.*?)```", text, re.S)
    assert m, f"no python block after {marker} in the README"
    return m.group(1)


@pytest.mark.skipif(importlib.util.find_spec("torchrl") is None, reason="torchrl is not installed (extra `torchrl`)")
def test_torchrl_snippet_runs():
    exec(compile(_snippet("<!-- torchrl-snippet -->"), "README.md:torchrl", "exec"), {})


def test_snippet_is_there():
    assert "PettingZooWrapper" in _snippet("<!-- torchrl-snippet -->")
