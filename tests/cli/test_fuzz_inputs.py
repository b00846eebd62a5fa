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
