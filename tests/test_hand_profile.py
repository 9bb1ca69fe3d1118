"""`HandProfile`: validation, YAML round trip, bad files, the model it builds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from handbridge.errors import HandbridgeError, HandProfileError
from handbridge.hand import HandModel, anthropometry
from handbridge.hand.profile import HandProfile, load_profile, save_profile


def test_round_trip_keeps_every_field(tmp_path: Path, rng: np.random.Generator) -> None:
    for side in ("right", "left"):
        prof = HandProfile(
            side=side,
            hand_length=float(rng.uniform(0.12, 0.28)),
            finger_scales=tuple(float(v) for v in rng.uniform(0.8, 1.2, 5)),  # type: ignore[arg-type]
            spread=float(rng.uniform(0.0, 0.003)),
            frames=int(rng.integers(1, 100)),
        )
        path = save_profile(prof, tmp_path / side / "hand.yaml")
        assert load_profile(path) == prof


def test_default_profile_builds_the_anthropometric_model() -> None:
    model = HandProfile(hand_length=0.193, side="left").model()
    ref = HandModel.default(side="left", hand_length=0.193)
    assert model.side == "left" and model.hand_length == pytest.approx(0.193)
    np.testing.assert_allclose(model.link_lengths, ref.link_lengths, rtol=1e-12)
    np.testing.assert_allclose(model.base_positions, ref.base_positions, rtol=1e-12)
    np.testing.assert_allclose(model.finger_radii, ref.finger_radii, rtol=1e-12)


def test_finger_scales_scale_each_fingers_links_only() -> None:
    scales = (1.0, 1.1, 0.95, 1.0, 0.9)
    model = HandProfile(hand_length=0.2, finger_scales=scales).model(coupling=0.5)
    links = anthropometry.segment_lengths(0.2) * np.array(scales)[:, None]
    np.testing.assert_allclose(model.link_lengths, links, rtol=1e-12)
    np.testing.assert_allclose(model.base_positions, anthropometry.base_positions(0.2))
    assert np.all(model.couplings == 0.5)


def test_partial_finger_scales_default_to_one(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("hand_length: 0.17\nfinger_scales: {index: 1.05}\n", encoding="utf-8")
    prof = load_profile(path)
    assert prof.finger_scales == (1.0, 1.05, 1.0, 1.0, 1.0) and prof.side == "right"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("hand_length: 0.5\n", r"hand_length must be a length in \[0.1, 0.3\] m, got 0.5"),
        ("hand_length: 0.05\n", r"in \[0.1, 0.3\] m, got 0.05"),
        ("hand_length: big\n", r"hand_length must be a length .* got 'big'"),
        ("hand_length: true\n", r"got True"),
        ("side: middle\nhand_length: 0.18\n", r"side must be one of 'left', 'right'"),
        ("hand_length: 0.18\nfinger_scales: {index: 2.0}\n", r"index must lie in \[0.7, 1.3\]"),
        ("hand_length: 0.18\nfinger_scales: {pinky: 1.0}\n", r"unknown finger\(s\) \['pinky'\]"),
        ("hand_length: 0.18\nfinger_scales: [1, 1, 1, 1, 1]\n", r"must map fingers"),
        ("hand_length: 0.18\nsize: 3\n", r"unknown key\(s\) \['size'\] .* valid: "),
        ("hand_length: 0.18\nversion: 2\n", r"version 2; this handbridge reads version 1"),
        ("hand_length: 0.18\nframes: -1\n", r"frames must be an integer >= 0"),
        ("hand_length: 0.18\nspread: -0.1\n", r"spread must be a length >= 0"),
        ("side: right\n", r"has no hand_length"),
        ("- 0.18\n", r"must be a mapping, got list"),
        ("hand_length: [0.18\n", r"is not valid YAML"),
    ],
)
def test_bad_files_name_the_bad_value(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(HandProfileError, match=match) as info:
        load_profile(path)
    assert isinstance(info.value, HandbridgeError) and "bad.yaml" in str(info.value)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(HandProfileError, match=r"cannot read hand profile .*missing.yaml"):
        load_profile(tmp_path / "missing.yaml")
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(HandProfileError, match="not a text"):
        load_profile(binary)
    with pytest.raises(HandProfileError, match="cannot write"):
        save_profile(HandProfile(), tmp_path)  # a folder


def test_constructor_validates() -> None:
    with pytest.raises(HandProfileError, match="five numbers"):
        HandProfile(finger_scales=(1.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(HandProfileError, match=r"thumb must lie in"):
        HandProfile(finger_scales=(0.5, 1.0, 1.0, 1.0, 1.0))
    with pytest.raises(HandProfileError, match="nan"):
        HandProfile(hand_length=float("nan"))
