"""Typed config tables: one-line refusals naming the key, and a TOML round trip."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass

import pytest

from o2o_select.core.configio import (
    ConfigError,
    convert,
    defaults_of,
    from_table,
    load_toml,
    merge,
    table_of,
    to_toml,
)
from o2o_select.core.errors import O2OError


@dataclass(frozen=True)
class _T:
    name: str
    steps: int = 10
    rate: float = 0.5
    hidden: tuple[int, ...] | None = None
    tags: tuple[str, ...] = ("a",)
    flag: bool = False
    seed: int = 0


def test_config_error_is_both_an_o2o_error_and_a_value_error() -> None:
    assert issubclass(ConfigError, O2OError) and issubclass(ConfigError, ValueError)


def test_from_table_converts_lists_to_tuples_and_ints_to_floats() -> None:
    t = from_table(_T, {"name": "x", "rate": 1, "hidden": [64, 64], "tags": ["b", "c"]}, "t")
    assert t == _T(name="x", rate=1.0, hidden=(64, 64), tags=("b", "c"))
    assert isinstance(t.rate, float)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"name": "x", "nope": 1}, "[t] nope: unknown key; known: name, steps,"),
        ({}, "[t] name: missing (required)"),
        ({"name": 3}, "[t] name: must be a string, got 3"),
        ({"name": "x", "steps": True}, "[t] steps: must be an integer, got True"),
        ({"name": "x", "steps": 1.5}, "[t] steps: must be an integer, got 1.5"),
        ({"name": "x", "rate": "fast"}, "[t] rate: must be a number, got 'fast'"),
        ({"name": "x", "hidden": []}, "[t] hidden: must be a non-empty list of integers, got []"),
        ({"name": "x", "hidden": [64, "a"]}, "[t] hidden: entries must be an integer, got 'a'"),
        ({"name": "x", "tags": ["a", "a"]}, "[t] tags: has duplicates: ['a', 'a']"),
        ({"name": "x", "flag": 1}, "[t] flag: must be true or false, got 1"),
        ({"name": "x", "steps": None}, "[t] steps: must be set (no null)"),
    ],
)
def test_from_table_refuses_in_one_line_naming_the_key(raw: dict, message: str) -> None:
    with pytest.raises(ConfigError) as e:
        from_table(_T, raw, "t")
    assert str(e.value).startswith(message)
    assert "\n" not in str(e.value)


def test_positive_ints_refuses_zero_only_when_asked() -> None:
    assert from_table(_T, {"name": "x", "seed": 0}, "t").seed == 0
    with pytest.raises(ConfigError, match=r"\[t\] seed: must be a positive integer, got 0"):
        from_table(_T, {"name": "x", "seed": 0}, "t", positive_ints=True)


def test_a_table_that_is_not_a_table_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"^\[t\]: must be a table, got list$"):
        from_table(_T, [1], "t")


def test_convert_keeps_none_for_optional_fields() -> None:
    assert convert(int | None, None, "k") is None
    assert convert(tuple[int, ...] | None, [1, 2], "k") == (1, 2)


def test_to_toml_round_trips_and_comments_unset_keys() -> None:
    t = _T(name="x", hidden=None, tags=("b",))
    text = to_toml(
        {"t": table_of(t), "strategy": {"cover": {"shortlist": 4}}},
        notes={"t.hidden": "unset: d3rlpy's default"},
    )
    assert "# hidden = ...  (unset: d3rlpy's default)" in text
    raw = tomllib.loads(text)
    assert from_table(_T, raw["t"], "t") == t
    assert raw["strategy"] == {"cover": {"shortlist": 4}}


def test_load_toml_names_the_file(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("x = = 1\n")
    with pytest.raises(ConfigError, match=rf"^{bad}: not valid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match=r"cannot read"):
        load_toml(tmp_path / "missing.toml")


# -- nested tables: a field whose type is a config dataclass ------------------------------
@dataclass(frozen=True)
class _Inner:
    rate: float = 0.5
    name: str = "x"

    def __post_init__(self) -> None:
        if self.rate < 0:
            raise O2OError(f"rate must be >= 0, got {self.rate}")


@dataclass(frozen=True)
class _Outer:
    steps: int = 10
    inner: _Inner = _Inner()


def test_a_dataclass_field_is_a_nested_table_read_with_the_same_rules() -> None:
    assert from_table(_Outer, {"inner": {"rate": 1}}, "t") == _Outer(inner=_Inner(rate=1.0))
    assert from_table(_Outer, {}, "t") == _Outer()
    with pytest.raises(ConfigError, match=r"^\[t\.inner\] nope: unknown key; known: rate, name$"):
        from_table(_Outer, {"inner": {"nope": 1}}, "t")
    with pytest.raises(ConfigError, match=r"^\[t\.inner\] name: must be a string, got 3$"):
        from_table(_Outer, {"inner": {"name": 3}}, "t")
    with pytest.raises(ConfigError, match=r"^\[t\.inner\]: must be a table, got int$"):
        from_table(_Outer, {"inner": 3}, "t")
    with pytest.raises(O2OError, match=r"^\[t\.inner\] rate must be >= 0, got -1.0$"):
        from_table(_Outer, {"inner": {"rate": -1}}, "t")


def test_defaults_of_writes_a_nested_default_as_its_table() -> None:
    assert defaults_of(_Outer) == {"steps": 10, "inner": {"rate": 0.5, "name": "x"}}


def test_a_nested_table_round_trips_through_toml() -> None:
    text = to_toml({"t": defaults_of(_Outer)})
    assert '[t]\nsteps = 10\n\n[t.inner]\nrate = 0.5\nname = "x"\n' in text
    assert from_table(_Outer, tomllib.loads(text)["t"], "t") == _Outer()


def test_merge_sets_nested_keys_one_by_one() -> None:
    raw = {"t": {"steps": 3, "inner": {"rate": 1.0, "name": "file"}}, "u": {"a": 1}}
    out = merge(raw, {"t": {"inner": {"rate": 2.0}}, "u": {}})
    assert out == {"t": {"steps": 3, "inner": {"rate": 2.0, "name": "file"}}, "u": {"a": 1}}
    assert raw["t"]["inner"]["rate"] == 1.0  # not changed in place
    assert merge({}, {"t": {"inner": {"rate": 2.0}}}) == {"t": {"inner": {"rate": 2.0}}}
    assert merge({"t": {"steps": 3}}, {"t": {"inner": {}}}) == {"t": {"steps": 3}}
