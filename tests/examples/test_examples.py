"""The examples run (shortened), as users would run them."""

from __future__ import annotations

import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_pd_feedback_example_tracks_and_saves_a_frame(tmp_path, capsys):
    m = _load("pd_feedback").main(["--duration", "5", "--out", str(tmp_path)])
    assert (tmp_path / "frame.png").stat().st_size > 1000
    assert m["position_error_mm"] < 50.0  # tracks: the reference moves by metres
    assert "mean position error" in capsys.readouterr().out
