"""Fuzzing (hypothesis): mutated banks, pool files and dataset files through the CLI are
either accepted and valid or refused with one line -- never a traceback, a hang or a blow-up."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from o2o_select.cli import main
from o2o_select.core.bank import load_bank, validate_bank
from o2o_select.core.errors import O2OError

FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
WEIRD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**30), 10**30),
    st.floats(allow_nan=True),
    st.text(max_size=5),
    st.lists(st.integers(-3, 3), max_size=3),
    st.just({}),
    st.just("[" * 50),
)


def _paths(d: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(d, list):
        for k, v in enumerate(d[:3]):
            out += _paths(v, (*prefix, k))
    return out


def _set(d: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    cur = d
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return d


def _one_line(capsys: pytest.CaptureFixture[str], rc: int) -> None:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err[-2000:]
    if rc != 0:
        assert rc == 2 and err.strip().splitlines()[-1].startswith("error:"), err[-500:]


@pytest.fixture(scope="module")
def bank_dict(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("fz") / "b.json"
    assert (
        main(
            [
                "bank",
                "synth",
                "-o",
                str(out),
                "--candidates",
                "3",
                "--checkpoints",
                "6",
                "--episodes",
                "2",
            ]
        )
        == 0
    )
    return json.loads(out.read_text())


@FUZZ
@given(
    data=st.data(),
    value=WEIRD,
    cut=st.integers(0, 400),
    how=st.sampled_from(["value", "truncate", "drop"]),
)
def test_mutated_banks(tmp_path_factory, capsys, bank_dict, data, value, cut, how):
    d = json.loads(json.dumps(bank_dict))
    path = data.draw(st.sampled_from(_paths(d)[1:]))
    if how == "drop" and isinstance(path[-1], str):
        parent = d
        for k in path[:-1]:
            parent = parent[k]
        parent.pop(path[-1])
        text = json.dumps(d)
    else:
        text = json.dumps(_set(d, path, value), allow_nan=True)
        if how == "truncate":
            text = text[: max(0, len(text) - cut)]
    p = tmp_path_factory.mktemp("fzb") / "bank.json"
    p.write_text(text)
    rc = main(["bank", "validate", str(p), "--budget", "200"])
    err = capsys.readouterr().err
    # the validator lists every problem, one line each, each naming the file; exit 1
    assert "Traceback" not in err and rc in (0, 1, 2), err[-2000:]
    assert all(
        line.startswith(str(p)) or line.startswith("error:") for line in err.strip().splitlines()
    )
    rc2 = main(
        ["replay", str(p), "--budget", "200", "--seeds", "1", "--strategies", "oe", "ft", "etc"]
    )
    _one_line(capsys, rc2)
    if rc2 == 0:  # accepted: then it is valid by the format's rules
        assert validate_bank(json.loads(text), p) == [] and load_bank(p).n_candidates >= 1


POOL = [
    {"name": "iql", "algo": "IQL", "hidden_units": [8, 8], "batch_size": 8},
    {"name": "rebrac", "algo": "ReBRAC", "learning_rate": 0.001},
]


@FUZZ
@given(data=st.data(), value=WEIRD)
def test_mutated_pool_files(tmp_path_factory, data, value):
    pytest.importorskip("d3rlpy")
    from o2o_select.rl.pool import load_pool_file

    d = json.loads(json.dumps(POOL))
    path = data.draw(st.sampled_from(_paths(d)[1:]))
    p = tmp_path_factory.mktemp("fzp") / "pool.json"
    p.write_text(json.dumps(_set(d, path, value), allow_nan=True))
    try:
        specs = load_pool_file(p)
    except O2OError as e:
        assert "\n" not in str(e)
        return
    assert specs and all(s.name and s.algo for s in specs)


@FUZZ
@given(
    key=st.sampled_from(["observations", "actions", "rewards", "terminals", "timeouts"]),
    how=st.sampled_from(["drop", "nan", "shape", "short", "dtype"]),
)
def test_mutated_dataset_files(tmp_path_factory, capsys, key, how):
    h5py = pytest.importorskip("h5py")
    n = 60
    rng = np.random.default_rng(0)
    arrays = {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 1)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": (np.arange(n) % 20 == 19),
    }
    a = arrays[key]
    if how == "drop":
        arrays.pop(key)
    elif how == "nan":
        arrays[key] = np.full(a.shape, np.nan, np.float32)
    elif how == "shape":
        arrays[key] = a.reshape(-1)[: n - 1] if a.ndim == 1 else a.reshape(n, -1, 1)
    elif how == "short":
        arrays[key] = a[: n // 2]
    else:
        arrays[key] = np.array(["x"] * len(a), dtype="S1")
    p = tmp_path_factory.mktemp("fzd") / "d.hdf5"
    with h5py.File(p, "w") as f:
        for k, v in arrays.items():
            f[k] = v
    rc = main(["dataset", "info", str(p)])
    _one_line(capsys, rc)


# -- issue 22: families of hostile input, each through every command that reads it ---------------
DEEP = 100_000  # far past Python's recursion limit


def _deep_json(n: int = DEEP) -> str:
    return "[" * n + "]" * n


def _deep_toml(n: int = DEEP) -> str:
    return "x = " + "[" * n + "]" * n + "\n"


def _commands_reading(path: str, kind: str, tmp: Any) -> list[list[str]]:
    """Every command line that reads ``path`` as a ``kind`` input (before any training)."""
    out = str(tmp / "out")
    if kind == "bank":
        return [
            ["bank", "validate", path],
            ["bank", "info", path],
            ["replay", path, "--budget", "40000", "--strategies", "oe"],
            ["compare", path, "--budget", "40000", "--seeds", "1", "--out", out],
            ["plot", path, "-o", str(tmp / "x.png")],
        ]
    if kind == "records":
        return [["compare", "--from-json", path, "--out", out]]
    if kind == "toml":
        return [
            ["experiment", path, "--plan"],
            ["config", "show", path],
            ["run", "--config", path, "--out", out],
        ]
    if kind == "pool":
        run = ["run", "--env", "Pendulum-v1", "--dataset", "random", "--budget", "1000"]
        return [[*run, "--pool", path, "--out", out]]
    return [["dataset", "info", path]]


@pytest.mark.parametrize(
    "kind, suffix, text",
    [
        ("bank", ".json", _deep_json()),
        ("bank", ".json", '{"candidates": ' + _deep_json(900) + "}"),
        ("records", ".json", _deep_json()),
        ("records", ".json", '[{"strategy": ' + _deep_json(900) + "}]"),
        ("toml", ".toml", _deep_toml()),
        ("toml", ".toml", "[online]\nbudget = " + "[" * 500 + "]" * 500 + "\n"),
        ("pool", ".json", _deep_json()),
        ("pool", ".json", '[{"name": "a", "algo": "IQL", "x": ' + _deep_json(900) + "}]"),
    ],
)
def test_deeply_nested_input_is_one_line(tmp_path, capsys, kind, suffix, text):
    """22.6: nesting ended in RecursionError tracebacks."""
    p = tmp_path / f"deep{suffix}"
    p.write_text(text)
    for args in _commands_reading(str(p), kind, tmp_path):
        rc = main(args)
        err = capsys.readouterr().err
        assert "Traceback" not in err and rc != 0, (args, err[-800:])
        assert err.strip().splitlines()[-1].startswith(("error:", str(p))), (args, err[-500:])


@pytest.mark.parametrize("kind", ["bank", "records", "toml", "pool", "dataset"])
def test_a_fifo_or_folder_as_input_is_refused_not_waited_on(tmp_path, capsys, kind):
    """22.13: a FIFO given as an input hung the command."""
    import os

    fifo = tmp_path / {"toml": "f.toml", "pool": "f.json", "dataset": "f.hdf5"}.get(kind, "f.json")
    os.mkfifo(fifo)
    folder = tmp_path / ("d" + fifo.suffix)
    folder.mkdir()
    for p in (fifo, folder):
        for args in _commands_reading(str(p), kind, tmp_path):
            rc = main(args)
            err = capsys.readouterr().err
            assert rc != 0 and "Traceback" not in err, (args, err[-800:])
            assert "not a regular file" in err or "folder" in err, (args, err[-500:])


NON_FINITE = st.sampled_from([1.7e308, -1.7e308, float("inf"), float("-inf"), float("nan"), 1e300])
CONFUSED = st.one_of(
    st.lists(st.integers(), min_size=1, max_size=2),
    st.just({}),
    st.just({"a": 1}),
    st.none(),
    st.booleans(),
    st.just("text"),
)


def _get(d: Any, path: tuple) -> Any:
    for k in path:
        d = d[k]
    return d


def _no_constant(name: str) -> Any:
    raise AssertionError(f"{name} written into a JSON file")


def _strict_json_files(folder: Any) -> None:
    for f in folder.glob("*.json"):
        json.loads(f.read_text(), parse_constant=_no_constant)


@FUZZ
@given(data=st.data(), value=st.one_of(NON_FINITE, CONFUSED))
def test_non_finite_huge_and_confused_bank_values(tmp_path_factory, capsys, bank_dict, data, value):
    """22.19 / 22.7: huge values gave nan ± nan tables with exit 0; wrong types, tracebacks."""
    d = json.loads(json.dumps(bank_dict))
    numeric = [p for p in _paths(d)[1:] if isinstance(_get(d, p), int | float)]
    path = data.draw(st.sampled_from(numeric))
    p = tmp_path_factory.mktemp("fzn") / "bank.json"
    p.write_text(json.dumps(_set(d, path, value), allow_nan=True))
    args = ["replay", str(p), "--budget", "40000", "--seeds", "1", "--strategies", "oe", "ours"]
    rc = main(args)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err, cap.err[-2000:]
    if rc == 0:  # accepted: every number shown is finite
        assert "nan" not in cap.out.lower() and "inf" not in cap.out.lower(), cap.out
    else:
        assert rc in (1, 2) and cap.err.strip().splitlines()[-1].startswith(("error:", str(p)))


@pytest.mark.parametrize("value", [1.7e308, -1.7e308, 1e300])
def test_huge_bank_values_are_refused_before_a_table(tmp_path, capsys, bank_dict, value):
    """22.19: 1.7e308 passed validation and compare wrote nan/inf tables (and NaN into JSON)."""
    d = json.loads(json.dumps(bank_dict))
    d["candidates"][0]["checkpoints"][1]["returns"][0] = value
    p = tmp_path / "bank.json"
    p.write_text(json.dumps(d))
    out = tmp_path / "c"
    rc = main(["compare", str(p), "--budget", "40000", "--seeds", "1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and err[-1].startswith((str(p), "error:")), err
    assert "Traceback" not in "\n".join(err) and not out.exists()


@pytest.fixture(scope="module")
def compare_records(tmp_path_factory, bank_dict) -> list[dict[str, Any]]:
    d = tmp_path_factory.mktemp("fzcr")
    p = d / "bank.json"
    p.write_text(json.dumps(bank_dict))
    assert (
        main(["compare", str(p), "--budget", "40000", "--seeds", "1", "--out", str(d / "c")]) == 0
    )
    _strict_json_files(d / "c")
    return json.loads((d / "c" / "records.json").read_text())


@pytest.mark.parametrize(
    "key, value",
    [
        ("strategy", ["ope"]),
        ("bank", {}),
        ("env", None),
        ("budget", "x"),
        ("budget", 1.5),
        ("seed", True),
        ("score", float("nan")),
        ("score", 1.7e308),
        ("score", "1"),
        ("dataset", 3),
        ("bank", ""),
    ],
)
def test_confused_compare_records(tmp_path, capsys, compare_records, key, value):
    """22.7: ``"strategy": ["ope"]``, ``"bank": {}``, a null env ended in tracebacks."""
    recs = json.loads(json.dumps(compare_records))
    recs[0][key] = value
    p = tmp_path / "records.json"
    p.write_text(json.dumps(recs, allow_nan=True))
    rc = main(["compare", "--from-json", str(p), "--out", str(tmp_path / "c")])
    _one_line(capsys, rc)
    assert rc == 2
