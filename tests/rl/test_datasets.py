"""Dataset layer: loading the three formats, every bad input, making datasets with a tiny SAC."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest

from o2o_select.core.errors import ConfigError, DatasetQualityError, DataWarning, O2OError
from o2o_select.rl.behavior import MEDIUM_FRACTION, check_levels, medium_position, pick_snapshots
from o2o_select.rl.datasets import (
    PROVENANCE_ATTR,
    DatasetConfig,
    action_scaler_for,
    dataset_from_arrays,
    import_d3rlpy,
    load_dataset,
    make_dataset,
    make_datasets,
    save_dataset,
)

# Three episodes: terminal (4 rows), timeout (5 rows), terminal (3 rows).
LENS = (4, 5, 3)
ENDS = ("terminal", "timeout", "terminal")


def _flat(obs_dim: int = 3, act_dim: int = 1, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = sum(LENS)
    d = {
        "observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }
    d["next_observations"] = np.roll(d["observations"], -1, axis=0)
    end = np.cumsum(LENS) - 1
    for e, how in zip(end, ENDS, strict=True):
        d["terminals" if how == "terminal" else "timeouts"][e] = True
    return d


def _write_d4rl(path: Path, d: dict[str, np.ndarray], attrs: dict | None = None) -> Path:
    with h5py.File(path, "w") as f:
        for k, v in d.items():
            f.create_dataset(k, data=v)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v
    return path


def _hand_returns(d: dict[str, np.ndarray]) -> list[float]:
    bounds = np.cumsum((0, *LENS))
    return [float(d["rewards"][a:b].sum()) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _minari_eps(seed: int = 0) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    eps = []
    for n, term in ((4, True), (5, False)):
        eps.append({
            "observations": rng.normal(size=(n + 1, 3)).astype(np.float32),
            "actions": rng.uniform(-1, 1, size=(n, 1)).astype(np.float32),
            "rewards": rng.normal(size=n).astype(np.float32),
            "terminations": np.array([False] * (n - 1) + [term]),
            "truncations": np.array([False] * (n - 1) + [not term]),
        })  # fmt: skip
    return eps


def _write_minari(path: Path, eps: list[dict[str, np.ndarray]]) -> Path:
    with h5py.File(path, "w") as f:
        for i, ep in enumerate(eps):
            g = f.create_group(f"episode_{i}")
            for k, v in ep.items():
                g.create_dataset(k, data=v)
        f.attrs["total_episodes"] = len(eps)
    return path


# ------------------------------------------------------------------ formats


def test_d4rl_with_next_observations_keeps_every_transition(tmp_path: Path) -> None:
    d = _flat()
    ds = load_dataset(_write_d4rl(tmp_path / "a.hdf5", d))
    assert ds.format == "d4rl"
    assert ds.n_episodes == 3
    assert ds.n_transitions == sum(LENS)
    assert ds.observation_shape == (3,) and ds.action_shape == (1,)
    np.testing.assert_allclose(ds.episode_returns, _hand_returns(d), rtol=1e-6)
    assert ds.behavior_value == pytest.approx(np.mean(_hand_returns(d)), rel=1e-6)
    st = ds.return_stats()
    assert st["min"] == pytest.approx(min(_hand_returns(d)), rel=1e-6)
    assert st["std"] == pytest.approx(np.std(_hand_returns(d)), rel=1e-5)
    # The timeout episode's final next-obs is the padding row.
    np.testing.assert_array_equal(ds.episodes[1].observations[-1], d["next_observations"][8])
    np.testing.assert_array_equal(ds.initial_observations, d["observations"][[0, 4, 9]])


def test_d4rl_without_next_observations_counts_like_d3rlpy(tmp_path: Path) -> None:
    d = _flat()
    del d["next_observations"]
    ds = load_dataset(_write_d4rl(tmp_path / "a.hdf5", d))
    from d3rlpy.dataset import MDPDataset

    ref = MDPDataset(d["observations"], d["actions"], d["rewards"], d["terminals"], d["timeouts"])
    assert ds.n_transitions == ref.transition_count == sum(LENS) - 1
    assert ds.behavior_value == pytest.approx(np.mean(_hand_returns(d)), rel=1e-6)


def test_trailing_rows_form_a_partial_episode(tmp_path: Path) -> None:
    d = _flat()
    d["terminals"][-1] = False  # last episode now has no flag
    ds = load_dataset(_write_d4rl(tmp_path / "a.hdf5", d))
    assert ds.n_episodes == 3 and ds.partial_episodes == (2,)
    assert ds.n_transitions == sum(LENS)
    assert ds.behavior_value == pytest.approx(np.mean(_hand_returns(d)[:2]), rel=1e-6)


def test_provenance_attr_read_back(tmp_path: Path) -> None:
    prov = {"env": "Pendulum-v1", "kind": "medium", "random_value": -1200.5}
    p = _write_d4rl(tmp_path / "a.hdf5", _flat(), {PROVENANCE_ATTR: json.dumps(prov)})
    assert load_dataset(p).provenance == prov


def test_minari_keeps_every_transition(tmp_path: Path) -> None:
    eps = _minari_eps()
    ds = load_dataset(_write_minari(tmp_path / "m.hdf5", eps))
    assert ds.format == "minari"
    assert ds.n_transitions == 9 and ds.n_episodes == 2
    np.testing.assert_array_equal(ds.episodes[1].observations[-1], eps[1]["observations"][-1])
    assert ds.episodes[0].terminated and not ds.episodes[1].terminated
    want = [float(e["rewards"].sum()) for e in eps]
    assert ds.behavior_value == pytest.approx(np.mean(want), rel=1e-6)
    # Minari dataset folder layout works too.
    (tmp_path / "mds" / "data").mkdir(parents=True)
    _write_minari(tmp_path / "mds" / "data" / "main_data.hdf5", eps)
    assert load_dataset(tmp_path / "mds").n_transitions == 9


def test_d3rlpy_dump_round_trip(tmp_path: Path) -> None:
    src = load_dataset(_write_minari(tmp_path / "m.hdf5", _minari_eps()))
    p = tmp_path / "dump.h5"
    with open(p, "w+b") as f:  # h5py reads while writing: "wb" fails
        src.buffer.dump(f)
    with h5py.File(p, "a") as f:
        f.attrs[PROVENANCE_ATTR] = json.dumps({"kind": "x"})
    ds = load_dataset(p)
    assert ds.format == "d3rlpy"
    assert ds.n_transitions == src.n_transitions == 9
    assert ds.provenance == {"kind": "x"}
    np.testing.assert_allclose(ds.episode_returns, src.episode_returns)
    # d3rlpy's own loader agrees.
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer

    with open(p, "rb") as f:
        assert ReplayBuffer.load(f, InfiniteBuffer()).transition_count == 9


def test_save_load_round_trip_and_overwrite(tmp_path: Path) -> None:
    src = load_dataset(_write_minari(tmp_path / "m.hdf5", _minari_eps()))
    src.provenance["note"] = np.float32(1.5)  # numpy scalars must serialise
    out = save_dataset(src, tmp_path / "out.hdf5")
    back = load_dataset(out)
    assert back.format == "d4rl" and back.n_transitions == 9
    assert back.provenance["note"] == 1.5
    np.testing.assert_allclose(back.episode_returns, src.episode_returns, rtol=1e-6)
    with pytest.raises(O2OError, match="exists"):
        save_dataset(src, out)
    save_dataset(src, out, overwrite=True)


# ------------------------------------------------------------------ bad input


def _bad_d4rl(tmp_path: Path, mutate) -> Path:  # type: ignore[no-untyped-def]
    d = _flat()
    mutate(d)
    return _write_d4rl(tmp_path / "bad.hdf5", d)


def _set(d: dict, key: str, idx: tuple, val: float) -> None:
    d[key][idx] = val


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda d: d.pop("rewards"), "'rewards'"),
        (lambda d: d.pop("timeouts"), "'timeouts'"),
        (lambda d: _set(d, "observations", (2, 1), np.nan), "'observations'"),
        (lambda d: _set(d, "rewards", (5,), np.inf), "'rewards'"),
        (lambda d: _set(d, "actions", (0, 0), -np.inf), "'actions'"),
        (lambda d: _set(d, "next_observations", (3, 0), np.nan), "'next_observations'"),
        (lambda d: d.update(actions=d["actions"][:-1]), "'actions' has 11 rows"),
        (
            lambda d: d.update(terminals=np.zeros(12, bool), timeouts=np.zeros(12, bool)),
            "no episode boundary",
        ),  # fmt: skip
        (lambda d: d.update({k: v[:0] for k, v in d.items()}), "no transitions"),
        (lambda d: d.update(observations=d["observations"][:, 0]), "expected (rows, dim)"),
    ],
)
def test_bad_d4rl_files(tmp_path: Path, mutate, needle: str) -> None:  # type: ignore[no-untyped-def]
    p = _bad_d4rl(tmp_path, mutate)
    with pytest.raises(O2OError) as e:
        load_dataset(p)
    assert str(p) in str(e.value) and needle in str(e.value)
    assert "\n" not in str(e.value)


def test_missing_not_hdf5_unknown_layout(tmp_path: Path) -> None:
    with pytest.raises(O2OError, match="no such dataset file"):
        load_dataset(tmp_path / "nope.hdf5")
    txt = tmp_path / "x.hdf5"
    txt.write_text("hello")
    with pytest.raises(O2OError, match="not a readable HDF5"):
        load_dataset(txt)
    with h5py.File(tmp_path / "odd.hdf5", "w") as f:
        f.create_dataset("foo", data=[1])
    with pytest.raises(O2OError, match=r"unknown layout \(found foo\)"):
        load_dataset(tmp_path / "odd.hdf5")
    p = _write_d4rl(tmp_path / "p.hdf5", _flat(), {PROVENANCE_ATTR: "{not json"})
    with pytest.raises(O2OError, match="o2o_provenance"):
        load_dataset(p)


def _minari_case(case: str) -> list[dict[str, np.ndarray]]:
    eps = _minari_eps()
    if case == "missing":
        del eps[1]["rewards"]
    elif case == "nan":
        eps[0]["actions"][1, 0] = np.nan
    elif case == "rows":
        eps[1]["observations"] = eps[1]["observations"][:-1]
    elif case == "flags":
        for e in eps:
            e["terminations"][:] = False
            e["truncations"][:] = False
    return eps


@pytest.mark.parametrize(
    ("case", "needle"),
    [
        ("missing", "missing key 'rewards'"),
        ("nan", "'episode_0/actions' holds 1 NaN"),
        ("rows", "'episode_1/observations' has 5 rows; expected 6"),
        ("flags", "no episode ends"),
    ],
)
def test_bad_minari_files(tmp_path: Path, case: str, needle: str) -> None:
    p = _write_minari(tmp_path / "m.hdf5", _minari_case(case))
    with pytest.raises(O2OError) as e:
        load_dataset(p)
    assert str(p) in str(e.value) and needle in str(e.value)


def test_bad_d3rlpy_dump(tmp_path: Path) -> None:
    src = load_dataset(_write_minari(tmp_path / "m.hdf5", _minari_eps()))
    p = tmp_path / "dump.h5"
    with open(p, "w+b") as f:  # h5py reads while writing: "wb" fails
        src.buffer.dump(f)
    with h5py.File(p, "a") as f:
        r = f["rewards_1"][()]
        r[0] = np.nan
        del f["rewards_1"]
        f.create_dataset("rewards_1", data=r)
    with pytest.raises(O2OError, match=r"dump\.h5: key 'rewards_1' holds 1 NaN"):
        load_dataset(p)
    with h5py.File(p, "a") as f:
        del f["actions_0"]
    with pytest.raises(O2OError, match="missing key 'actions_0'"):
        load_dataset(p)


def test_shape_mismatch_vs_env(tmp_path: Path) -> None:
    ok = _write_d4rl(tmp_path / "ok.hdf5", _flat(3, 1))
    assert load_dataset(ok, env_id="Pendulum-v1").n_transitions == sum(LENS)
    p = _write_d4rl(tmp_path / "o.hdf5", _flat(4, 1))
    with pytest.raises(O2OError, match=r"o\.hdf5: observation shape \(4,\) .* \(3,\)"):
        load_dataset(p, env_id="Pendulum-v1")
    p = _write_d4rl(tmp_path / "a.hdf5", _flat(3, 2))
    with pytest.raises(O2OError, match=r"a\.hdf5: action shape \(2,\) .* \(1,\)"):
        load_dataset(p, env_id="Pendulum-v1")
    with pytest.raises(O2OError, match="unknown environment"):
        load_dataset(ok, env_id="NoSuchEnv-v9")


def test_out_of_bounds_actions_warn(tmp_path: Path) -> None:
    d = _flat()
    d["actions"][0, 0] = 5.0  # Pendulum's bound is 2
    with pytest.warns(DataWarning, match="action bounds"):
        load_dataset(_write_d4rl(tmp_path / "a.hdf5", d), env_id="Pendulum-v1")


def test_dataset_from_arrays_empty_after_dropping() -> None:
    # One timeout row without next obs is no transition at all.
    with pytest.raises(O2OError, match="no transitions"):
        dataset_from_arrays(np.zeros((1, 3)), np.zeros((1, 1)), np.zeros(1), [False], [True])


# ------------------------------------------------------------------ making


def test_action_scaler_for() -> None:
    import gymnasium as gym

    import_d3rlpy()
    from d3rlpy.preprocessing import MinMaxActionScaler

    sc = action_scaler_for(gym.make("Pendulum-v1"))
    assert isinstance(sc, MinMaxActionScaler)
    np.testing.assert_allclose(sc.minimum, [-2.0])
    np.testing.assert_allclose(sc.maximum, [2.0])
    assert action_scaler_for(gym.spaces.Box(-1.0, 1.0, (2,))) is None
    with pytest.raises(O2OError, match="infinite"):
        action_scaler_for(gym.spaces.Box(-np.inf, np.inf, (2,)))


def test_pick_snapshots_rule() -> None:
    # random -100, best 100: target -100 + 0.4 * 200 = -20 -> snapshot with -15.
    mi, ei, target = pick_snapshots([-90.0, -15.0, 40.0, 100.0, 100.0], -100.0)
    assert (mi, ei) == (1, 3) and target == pytest.approx(-100 + MEDIUM_FRACTION * 200)


def test_medium_position_by_hand() -> None:
    # random 20, medium 50, best 95: (50 - 20) / (95 - 20) = 0.4; negative returns alike.
    assert medium_position(20.0, 50.0, 95.0) == pytest.approx(0.4)
    assert medium_position(-1200.0, -930.0, -125.0) == pytest.approx(270 / 1075)
    assert np.isnan(medium_position(20.0, 18.0, 20.0))  # best never beat random: no scale


def test_check_levels_refuses_a_medium_outside_its_range() -> None:
    check_levels("E", 0, 20.0, 50.0, 95.0, (0.2, 0.7))  # 0.4: inside
    check_levels("E", 0, 20.0, 21.0, 95.0, None)  # no gate: anything goes
    with pytest.raises(
        DatasetQualityError, match=r"E seed 1: .* 0\.15 of the way .*\[0\.2, 0\.7\]"
    ):
        check_levels("E", 1, -286.0, -220.0, 154.0, (0.2, 0.7))  # v1's HalfCheetah s1, roughly
    with pytest.raises(DatasetQualityError, match="does not beat the random policy"):
        check_levels("E", 0, 20.0, 19.0, 19.5, (0.2, 0.7))
    with pytest.raises(ConfigError, match=r"\[dataset\] medium_range"):
        DatasetConfig(medium_range=(0.7, 0.2))


def test_a_gated_dataset_is_refused_before_any_rollout(monkeypatch: pytest.MonkeyPatch) -> None:
    # One snapshot: medium is the best snapshot, at position 1 (or nan): outside [0, 0.5].
    import o2o_select.rl.behavior as behavior

    def no_rollout(*a: object, **k: object) -> None:
        raise AssertionError("a rollout ran before the gate")

    monkeypatch.setattr(behavior, "rollout", no_rollout)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        with pytest.raises(DatasetQualityError, match="Pendulum-v1 seed 3"):
            make_datasets("Pendulum-v1", ["medium"], 70, seed=3,
                          **{**TINY, "n_snapshots": 1, "medium_range": (0.0, 0.5)})  # fmt: skip


TINY = dict(sac_steps=300, hidden=(32, 32), batch_size=32, n_snapshots=3, eval_episodes=1,
            random_episodes=1, random_steps=50, max_episode_steps=50, progress=False)  # fmt: skip


@pytest.fixture(scope="module")
def made() -> dict:
    kinds = ["random", "medium", "medium-replay", "medium-expert", "expert"]
    with warnings.catch_warnings():  # 300 SAC steps may not beat random; that warning is fine
        warnings.simplefilter("ignore", UserWarning)
        return make_datasets("Pendulum-v1", kinds, 70, seed=3, **TINY)


@pytest.mark.slow
def test_make_all_kinds_exact_counts_and_provenance(made: dict, tmp_path: Path) -> None:
    for kind, ds in made.items():
        assert ds.n_transitions == 70, kind
        prov = ds.provenance
        assert prov["kind"] == kind and prov["env"] == "Pendulum-v1" and prov["seed"] == 3
        assert prov["n_transitions"] == 70 and np.isfinite(prov["random_value"])
        assert "d3rlpy" in prov["versions"]
        p = save_dataset(ds, tmp_path / f"{kind}.hdf5")
        with h5py.File(p) as f:
            assert f["observations"].shape == (70, 3)  # rows == transitions
            rew, ends = f["rewards"][()], np.flatnonzero(f["terminals"][()] | f["timeouts"][()])
        back = load_dataset(p, env_id="Pendulum-v1")
        assert back.n_transitions == 70 and back.provenance["kind"] == kind
        # v_B by hand: mean return of the complete episodes.
        rets = [s.sum() for s in np.split(rew, ends[:-1] + 1)]
        keep = [r for i, r in enumerate(rets) if i not in set(prov["partial_episodes"])] or rets
        assert back.behavior_value == pytest.approx(float(np.mean(keep)), rel=1e-5)
    sac = made["medium"].provenance["sac"]
    assert sac["snapshot_steps"] == [100, 200, 300] and len(sac["snapshot_returns"]) == 3
    assert (
        sac["medium_snapshot"]["index"]
        == pick_snapshots(sac["snapshot_returns"], made["medium"].provenance["random_value"])[0]
    )
    assert made["expert"].provenance["sac"]["expert_snapshot"]["index"] == int(
        np.argmax(sac["snapshot_returns"])
    )
    rv = made["medium"].provenance["random_value"]
    pos = medium_position(rv, sac["medium_snapshot"]["value"], sac["expert_snapshot"]["value"])
    assert sac["medium_position"] == (None if np.isnan(pos) else pytest.approx(pos))
    # random: 50-step episode + 20-step cut one.
    assert made["random"].n_episodes == 2 and made["random"].partial_episodes == (1,)
    # medium-expert: 35 medium steps then 35 expert steps, both halves cut.
    assert made["medium-expert"].partial_episodes == (0, 1)
    # medium-replay: the 70 SAC steps before the medium snapshot; starts mid-episode.
    mr = made["medium-replay"]
    m = sac["medium_snapshot"]["step"]
    assert mr.provenance["sac"]["replay_window"] == [m - 70, m]
    assert mr.provenance["cut_start_episodes"] == [0]
    assert mr.initial_observations.shape == (mr.n_episodes - 1, 3)


@pytest.mark.slow
def test_random_kind_is_seeded() -> None:
    kw = dict(TINY, random_episodes=1)
    a = make_dataset("Pendulum-v1", "random", 30, seed=1, **kw)
    b = make_dataset("Pendulum-v1", "random", 30, seed=1, **kw)
    np.testing.assert_array_equal(a.episodes[0].actions, b.episodes[0].actions)
    assert a.provenance["random_value"] == b.provenance["random_value"]


def test_make_rejects_bad_arguments() -> None:
    with pytest.raises(O2OError, match="unknown dataset kind 'expertish'"):
        make_dataset("Pendulum-v1", "expertish", 10)
    with pytest.raises(O2OError, match="n_transitions"):
        make_dataset("Pendulum-v1", "random", 0)


@pytest.mark.slow
def test_medium_replay_short_of_sac_steps_keeps_what_sac_saw() -> None:
    kw = dict(TINY, sac_steps=60, n_snapshots=1, random_steps=40)
    with pytest.warns(DataWarning, match="medium-replay: the medium snapshot is at SAC step 60"):
        ds = make_dataset("Pendulum-v1", "medium-replay", 100, **kw)
    assert ds.n_transitions == 60
    assert ds.provenance["sac"]["replay_window"] == [0, 60]


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("random_value", [1, 2], "random_value must be a finite number"),
        ("random_value", "x", "random_value must be a finite number"),
        ("random_value", True, "random_value must be a finite number"),
        ("random_value", 1e400, "random_value must be a finite number"),
        ("kind", 3, "kind must be a string"),
        ("sac", [1], "sac must be a JSON object"),
    ],
)
def test_provenance_fields_a_run_reads_are_checked_at_load(tmp_path, key, value, needle):
    """Issue 22.5: random_value = [1, 2] passed dataset info, then failed after pretraining."""
    text = json.dumps({key: value}).replace("1e+400", "Infinity")
    p = _write_d4rl(tmp_path / "p.hdf5", _flat(), {PROVENANCE_ATTR: text})
    with pytest.raises(O2OError, match=needle) as e:
        load_dataset(p)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("terminated_0", np.zeros(0, np.float32), r"'terminated_0' must hold one flag.*empty"),
        ("terminated_0", np.array([0.5]), r"'terminated_0' must hold one flag"),
        ("num_episodes", np.array([1, 2]), r"'num_episodes' must hold one non-negative integer"),
        ("num_episodes", np.array(-1), r"'num_episodes' must hold one non-negative integer"),
        ("num_episodes", np.array(1.5), r"'num_episodes' must hold one non-negative integer"),
    ],
)
def test_d3rlpy_dump_with_odd_counts_is_one_line(tmp_path: Path, key, value, needle) -> None:
    """Issue 22.8: an empty ``terminated_0`` or ``num_episodes = [1, 2]`` were tracebacks."""
    src = load_dataset(_write_minari(tmp_path / "m.hdf5", _minari_eps()))
    p = tmp_path / "dump.h5"
    with open(p, "w+b") as f:
        src.buffer.dump(f)
    with h5py.File(p, "a") as f:
        del f[key]
        f.create_dataset(key, data=value)
    with pytest.raises(O2OError, match=needle) as e:
        load_dataset(p)
    assert "\n" not in str(e.value) and str(p) in str(e.value)


def test_arrays_each_under_the_limit_are_refused_when_they_exceed_it_together(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 22.18: the size guard checked each array alone, so six arrays each under the
    limit could exhaust memory together."""
    import o2o_select.rl.datasets.load as load_mod

    d = _flat()
    p = _write_d4rl(tmp_path / "d.hdf5", d)
    biggest = max(np.asarray(v).nbytes for v in d.values())
    total = sum(np.asarray(d[k]).nbytes for k in d)
    monkeypatch.setattr(load_mod, "max_dataset_bytes", lambda: total)
    assert load_dataset(p).n_transitions == sum(LENS)  # exactly at the limit: loads
    monkeypatch.setattr(load_mod, "max_dataset_bytes", lambda: max(biggest, total // 2))
    with pytest.raises(O2OError, match=r"together, more than this machine can load") as e:
        load_dataset(p)
    assert "\n" not in str(e.value)
    assert load_mod._READ_BYTES.get() is None  # the count ends with the load
