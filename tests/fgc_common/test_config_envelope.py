"""Pure parts of fgc_common: typed config with env overrides and clear errors, envelopes, clock."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pydantic import Field

from fgc_common.clock import rfc3339_ms
from fgc_common.config import ConfigError, Section, load_config
from fgc_common.envelope import Sequencer, make_envelope
from fgc_common.schemas import InvalidMessage, loads_strict, store

ASSETS = Path(__file__).parent / "assets"
REPO = Path(__file__).resolve().parents[2]


class Demo(Section):
    speed: float = Field(gt=0)
    names: list[str] = Field(default_factory=list)


def test_good_config_loads_own_table_and_ignores_other_tables():
    cfg = load_config("demo", Demo, ASSETS / "good.toml")
    assert cfg.rig.name == "north" and cfg.broker.port == 1884 and cfg.broker.host == "127.0.0.1"
    assert cfg.service.speed == 2.5 and cfg.service.names == ["a", "b"]
    assert cfg.digest.startswith("sha256:")


def test_typo_is_an_error_naming_the_key():
    with pytest.raises(ConfigError) as err:
        load_config("demo", Demo, ASSETS / "bad-typo.toml")
    assert "[broker] hots" in str(err.value) and "bad-typo.toml" in str(err.value)


def test_bad_values_name_table_key_and_value():
    with pytest.raises(ConfigError) as err:
        load_config("demo", Demo, ASSETS / "bad-value.toml")
    text = str(err.value)
    assert "[broker] port" in text and "70000" in text
    assert "[demo] speed" in text and "-2.0" in text


def test_missing_file_and_missing_table(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config("demo", Demo, tmp_path / "nope.toml")
    (tmp_path / "x.toml").write_text("[rig]\nname='a'\n")
    with pytest.raises(ConfigError, match=r"missing table \[demo\]"):
        load_config("demo", Demo, tmp_path / "x.toml")
    (tmp_path / "y.toml").write_text("[rig\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config("demo", Demo, tmp_path / "y.toml")


def test_environment_overrides_single_values(monkeypatch):
    monkeypatch.setenv("FGC_BROKER__PORT", "1999")
    monkeypatch.setenv("FGC_DEMO__SPEED", "7.5")
    cfg = load_config("demo", Demo, ASSETS / "good.toml")
    assert cfg.broker.port == 1999 and cfg.service.speed == 7.5
    monkeypatch.setenv("FGC_DEMO__SPEED", "fast")
    with pytest.raises(ConfigError, match=r"\[demo\] speed"):
        load_config("demo", Demo, ASSETS / "good.toml")


def test_config_path_from_environment(monkeypatch):
    monkeypatch.setenv("FGC_CONFIG", str(ASSETS / "good.toml"))
    assert load_config("demo", Demo).rig.name == "north"


def test_shipped_configs_are_valid_toml_with_the_common_tables():
    import tomllib

    for name in ("sim.toml", "rig.example.toml"):
        path = REPO / "config" / name
        if not path.exists():
            pytest.fail(f"config/{name} is missing")
        data = tomllib.loads(path.read_text())
        assert {"rig", "broker", "logging"} <= set(data), name


def test_envelope_fields_and_sequence():
    seq = Sequencer()
    a = make_envelope("fgc/rig1/x", "fgc.motor.cmd.v1", {"command_id": "c", "action": "stop"}, seq.next())
    b = make_envelope("fgc/rig1/x", "fgc.motor.cmd.v1", {"command_id": "c", "action": "stop"}, seq.next())
    assert (a["sequence"], b["sequence"]) == (1, 2)
    assert a["id"] != b["id"] and a["id"][14] == "7"  # UUIDv7
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z", a["time"])
    store().validate_event(a)


def test_rfc3339_is_utc_with_milliseconds():
    assert rfc3339_ms(1797130000123) == "2026-12-13T02:46:40.123Z"
    assert rfc3339_ms(5) == "1970-01-01T00:00:00.005Z"


@pytest.mark.parametrize("text", ["NaN", "[Infinity]", '{"a": -Infinity}', "1e999"])
def test_strict_json_refuses_non_finite_numbers(text):
    with pytest.raises(ValueError):
        loads_strict(text)


def test_parse_refuses_non_object_and_oversize():
    with pytest.raises(InvalidMessage) as err:
        store().parse(b"[1]")
    assert err.value.code == "input.invalid_envelope"
    with pytest.raises(InvalidMessage) as err:
        store().parse(b" " * 70000)
    assert err.value.code == "input.too_large"
