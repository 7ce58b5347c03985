"""Tests of mgtorch/reporting.py: the value spelling and the "which fields differ" rule both reports use."""

from __future__ import annotations

from omegaconf import OmegaConf

from mgtorch.reporting import differing_fields, setting_text


def test_setting_text_spells_values_as_hydra_overrides_take_them() -> None:
    values = {"flag": True, "off": False, "none": None, "dims": [256, 512, 1024], "pair": (0.95, 0.999), "lr": 1e-4}
    text = {k: setting_text(v) for k, v in values.items()}
    assert text == {"flag": "true", "off": "false", "none": "null", "dims": "256,512,1024", "pair": "0.95,0.999",
                    "lr": "0.0001"}
    # each one, given back as a command-line override, parses to the value it came from
    parsed = OmegaConf.to_container(OmegaConf.from_dotlist([f"{k}={v}" for k, v in text.items() if k != "dims"
                                                            and k != "pair"]))
    assert parsed == {k: v for k, v in values.items() if k not in ("dims", "pair")}


def test_differing_fields_with_and_without_a_missing_value() -> None:
    settings = [{"a": "1", "b": "x", "c": "k"}, {"a": "2", "b": "x"}, {"a": "1", "b": "x", "c": "k"}]
    assert differing_fields(settings) == ["a"]  # c is unknown in the second run: not a difference
    assert differing_fields(settings, missing="-") == ["a", "c"]  # c absent counts as "-"
    assert differing_fields([]) == [] and differing_fields([{"a": "1"}]) == []
