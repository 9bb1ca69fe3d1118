"""`handbridge.commands.output`: the one place a command chooses JSON or text."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from handbridge.cli import main
from handbridge.commands.output import key_values, print_result


def _args(as_json: bool) -> argparse.Namespace:
    return argparse.Namespace(json=as_json)


def test_json_form_is_strict_json_and_skips_the_text(capsys: pytest.CaptureFixture[str]) -> None:
    called = []
    record = {"frames": 3, "error": float("nan"), "q": np.arange(2.0)}
    print_result(_args(True), record, lambda: called.append(1))
    out = capsys.readouterr().out
    assert called == []  # the text is not even formatted
    assert json.loads(out) == {"frames": 3, "error": None, "q": [0.0, 1.0]}
    assert out.startswith('{\n  "frames": 3')  # two spaces a level by default


def test_json_form_on_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    print_result(_args(True), {"a": 1, "b": [1, 2]}, "unused", indent=None)
    assert capsys.readouterr().out == '{"a": 1, "b": [1, 2]}\n'


def test_text_form_string_or_function(capsys: pytest.CaptureFixture[str]) -> None:
    print_result(_args(False), {"a": 1}, "a is 1")
    assert capsys.readouterr().out == "a is 1\n"
    print_result(_args(False), {"a": 1}, lambda: print("line 1\nline 2"))
    assert capsys.readouterr().out == "line 1\nline 2\n"


def test_key_values_right_aligns_the_keys() -> None:
    assert key_values({"frames": 3, "out": "x.npz"}, 8) == "  frames: 3\n     out: x.npz"


def test_hand_model_prints_the_same_values_in_both_forms(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["hand", "model", "--hand-length", "0.2", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert main(["hand", "model", "--hand-length", "0.2"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0] == f"{info['side']} hand, hand length 200.0 mm"
    assert not text.lstrip().startswith("{")
