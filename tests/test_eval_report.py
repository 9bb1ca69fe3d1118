"""eval --report: the PNG plots exist, are pictures, and the HTML page shows them."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import ConfigError

pytest.importorskip("matplotlib", reason="optional resource: matplotlib (the [report] extra)")

from handbridge.vision.report import PLOTS, write_report

PNG = b"\x89PNG\r\n\x1a\n"


def _rows_and_errors(rng: np.random.Generator) -> tuple[list[dict], dict]:
    rows, errors = [], {}
    for seq in ("waving", "pinch_grasp+object"):
        for method, scale in (("dtw", 1e-3), ("icp", 3e-3)):
            e = rng.normal(scale=scale, size=(12, 5, 3))
            e[3, 2] = np.nan  # a tip not measured
            e[7] = np.nan  # a frame without any tip
            errors[(seq, method)] = e
            d = np.linalg.norm(e, axis=2)
            rows.append({"sequence": seq, "method": method, "frames": 12,
                         "tip_median_mm": float(np.nanmedian(d) * 1e3),
                         "tip_p90_mm": float(np.nanpercentile(d, 90) * 1e3),
                         "tip_x_mm": 0.5, "tip_y_mm": 0.6, "tip_z_mm": None,
                         "tips_measured": int(np.isfinite(d).sum())})  # fmt: skip
    return rows, errors


def _check(out: Path, page: Path) -> str:
    assert page == out / "index.html"
    text = page.read_text()
    for name in PLOTS:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 5000, name
        assert f'src="{name}"' in text
    return text


def test_plots_and_page(tmp_path: Path, rng: np.random.Generator) -> None:
    rows, errors = _rows_and_errors(rng)
    page = write_report(tmp_path / "r", rows, errors, "the table\nas printed")
    text = _check(tmp_path / "r", page)
    assert "pinch_grasp+object" in text and "<td>-</td>" in text  # None shows as '-'
    assert f"{rows[1]['tip_median_mm']:.2f}" in text and "as printed" in text
    with pytest.raises(ConfigError, match="nothing was evaluated"):
        write_report(tmp_path / "empty", [], {})


def test_missing_matplotlib_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from handbridge.cli import main

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    code = main(["eval", "--sequences", "waving", "--frames", "2", "--report", str(tmp_path)])
    assert code == 1 and "pip install 'handbridge[report]'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir()), "refused before any work"


def test_eval_report_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from handbridge.cli import main

    out = tmp_path / "report"
    args = ["eval", "--sequences", "waving", "--method", "both", "--frames", "3", "--no-skin"]
    assert main([*args, "--report", str(out)]) == 0
    text = _check(out, out / "index.html")
    assert text.count("<td>waving</td>") == 2 and ">dtw<" in text and ">icp<" in text
    assert "report:" in capsys.readouterr().err


def test_pair_report_pages_per_hand(tmp_path: Path, rng: np.random.Generator) -> None:
    from handbridge.evaluation_pair import write_pair_report

    rows, errors = [], {}
    for side, scale in (("left", 1e-3), ("right", 4e-3)):
        one_rows, one_errors = _rows_and_errors(rng)
        for r in one_rows:
            r.update(hand=side, swaps=0, tips_hidden=7, hidden_flagged=6, hidden_wrong=1)
        rows.extend(one_rows)
        errors[side] = {k: e * scale * 1e3 for k, e in one_errors.items()}
    page = write_pair_report(tmp_path / "r", rows, errors, "both hands\nas printed")
    assert page == tmp_path / "r" / "index.html"
    text = page.read_text()
    for side in ("left", "right"):
        hand_text = _check(tmp_path / "r" / side, tmp_path / "r" / side / "index.html")
        assert hand_text.count("<td>waving</td>") == 2  # only this hand's rows
        assert f'href="{side}/index.html"' in text
        for name in PLOTS:
            assert f'src="{side}/{name}"' in text
    assert text.count("<td>left</td>") == 4 and text.count("<td>right</td>") == 4
    assert "<th>swaps</th>" in text and "as printed" in text
    with pytest.raises(ConfigError, match="nothing was evaluated"):
        write_pair_report(tmp_path / "empty", [], {})


def test_eval_report_cli_two_hands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from handbridge.cli import main

    out = tmp_path / "report"
    args = ["eval", "--hands", "2", "--sequences", "crossing", "--frames", "2", "--method", "dtw"]
    assert main([*args, "--detector", "none", "--report", str(out)]) == 0
    text = out.joinpath("index.html").read_text()
    assert text.count("<td>crossing</td>") == 2 and "<td>left</td>" in text
    for side in ("left", "right"):
        _check(out / side, out / side / "index.html")
    assert "report:" in capsys.readouterr().err
    assert main([*args, "--report", str(out / "left" / "index.html")]) == 1  # a file
