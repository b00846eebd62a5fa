"""Evaluation by transitions and the live arena (real d3rlpy + real envs, tiny)."""

from __future__ import annotations

import pytest

pytest.importorskip("d3rlpy")

import json
import warnings

import d3rlpy
import numpy as np

from o2o_select.core.errors import BudgetExceededError, O2OError
from o2o_select.core.ledger import BudgetLedger
from o2o_select.rl.envs import make_env
from o2o_select.rl.evaluate import (
    PartialEpisodeWarning,
    StepCounter,
    evaluate_episodes,
    evaluate_transitions,
)
from o2o_select.rl.live import LiveArena
from o2o_select.rl.pool import build_algo, env_action_bounds, pretrain

EP = 50  # Pendulum episodes cut to 50 steps: whole episodes fit tiny budgets
ENV_KW = {"max_episode_steps": EP}


@pytest.fixture(scope="module")
def policy(tiny_spec):
    return build_algo(tiny_spec("p", "IQL"), make_env("Pendulum-v1", 0), seed=0)


def test_evaluate_transitions_exact_steps_and_partial(policy):
    env = StepCounter(make_env("Pendulum-v1", 0, **ENV_KW))
    r = evaluate_transitions(policy, env, 2 * EP + 17, seed=5)
    assert env.steps == 2 * EP + 17 == r.steps
    assert r.lengths == [EP, EP] and r.n_episodes == 2
    assert r.partial_length == 17
    assert r.estimate == pytest.approx(np.mean(r.returns))
    assert env.episode_returns == r.returns  # the counter agrees on completed episodes
    # reproducible for a seed; another seed gives other start states
    r2 = evaluate_transitions(policy, env, 2 * EP + 17, seed=5)
    assert r2.returns == r.returns and r2.partial_return == r.partial_return
    assert evaluate_transitions(policy, env, EP, seed=6).returns != r.returns[:1]
    assert env.steps == 2 * (2 * EP + 17) + EP


def test_evaluate_transitions_without_complete_episode_warns(policy):
    env = StepCounter(make_env("Pendulum-v1", 0, **ENV_KW))
    with pytest.warns(PartialEpisodeWarning):
        r = evaluate_transitions(policy, env, 20, seed=0)
    assert env.steps == 20 and r.n_episodes == 0 and r.returns == []
    assert r.partial_length == 20 and r.estimate == r.partial_return
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exact = evaluate_transitions(policy, env, EP, seed=0)  # ends exactly on an episode
    assert exact.n_episodes == 1 and exact.partial_length == 0
    with pytest.raises(O2OError):
        evaluate_transitions(policy, env, 0, seed=0)


def test_evaluate_terminating_env_and_episodes(tiny_spec):
    env = StepCounter(make_env("InvertedPendulumBulletEnv-v0", 0))
    algo = build_algo(tiny_spec("q", "IQL"), env, seed=0)
    r = evaluate_transitions(algo, env, 150, seed=1)
    assert env.steps == 150 and sum(r.lengths) + r.partial_length == 150
    assert r.n_episodes >= 1 and all(n < 1000 for n in r.lengths)  # terminations, not timeouts
    e = evaluate_episodes(algo, env, 3, seed=1)
    assert e.n_episodes == 3 and e.partial_length == 0 and e.steps == sum(e.lengths)
    assert e.returns[:1] == r.returns[:1]  # same seed, same first episode


# -- live arena -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def pool(tmp_path_factory, pendulum_ds, tiny_spec):
    out = tmp_path_factory.mktemp("live")
    bounds = env_action_bounds(make_env("Pendulum-v1"))
    specs = [tiny_spec("IQL-t", "IQL"), tiny_spec("ReBRAC-t", "ReBRAC")]
    for s in specs:
        pretrain(s, pendulum_ds, 30, out, seed=0, action_bounds=bounds)
    return out, specs


def _arena(pool, ds, budget, out=None, **kw):
    out_dir, specs = pool
    args = {
        "finetune_steps": 70,
        "eval_steps": 60,
        "seed": 0,
        "ope": [1.0, 2.0],
        "env_kwargs": ENV_KW,
    }
    args.update(kw)
    return LiveArena(specs, ds, "Pendulum-v1", out or out_dir, ledger=BudgetLedger(budget), **args)


def test_finetune_and_evaluate_spend_exactly_what_is_charged(pool, pendulum_ds):
    ar = _arena(pool, pendulum_ds, 70 + 60 + 60 + 50)
    assert ar.behavior_value == pytest.approx(
        np.mean([np.sum(e.rewards) for e in pendulum_ds.episodes])
    )
    assert [c.ope for c in ar.candidates] == [1.0, 2.0] and ar.candidates[1].algo == "ReBRAC"
    assert ar.finetune(0) == 1
    assert ar.ledger.spent == ar.env_steps == 70
    assert ar.env_steps_by_kind == {"finetune": 70, "evaluate": 0}
    tr = ar.last_train_episodes(0)
    assert tr["lengths"] == [EP] and len(tr["returns"]) == 1  # 70 steps: one whole episode
    ev = ar.evaluate(0)
    assert (ev.candidate, ev.checkpoint, ev.steps, ev.n_episodes) == (0, 1, 60, 1)
    assert ar.ledger.spent == ar.env_steps == 130
    ar.evaluate(1)  # the pretrained ReBRAC, checkpoint 0
    assert ar.ledger.spent == ar.env_steps == 190
    # refused charges run nothing
    with pytest.raises(BudgetExceededError):
        ar.finetune(1)
    with pytest.raises(BudgetExceededError):
        ar.evaluate(0, steps=51)
    assert ar.ledger.spent == ar.env_steps == 190 and ar.checkpoint(1) == 0
    meta = json.loads((pool[0] / "IQL-t" / "ft_1.json").read_text())
    assert meta["env_steps"] == 70 and meta["grad_step"] == 30 + 70 and meta["train"] == tr


def test_rebrac_gets_an_explorer_iql_does_not(pool, pendulum_ds):
    ar = _arena(pool, pendulum_ds, 1)
    assert ar.needs_explorer(1) and not ar.needs_explorer(0)
    ex = ar._explorer(ar.algo(1))
    assert isinstance(ex, d3rlpy.algos.NormalNoise)
    assert float(np.ravel(ex._std)[0]) == pytest.approx(0.1 * 2.0)  # relative to the ±2 range


def test_checkpoints_restore_resume_and_export(pool, pendulum_ds, tmp_path):
    out_dir, specs = pool
    import shutil

    work = tmp_path / "run"
    for s in specs:  # a private copy of the pretrained pool
        shutil.copytree(out_dir / s.name, work / s.name, ignore=shutil.ignore_patterns("ft_*"))
    s0 = np.stack([e.observations[0] for e in pendulum_ds.episodes])
    ar = _arena(pool, pendulum_ds, 10_000, out=work, max_loaded=1)
    ar.finetune(1)
    ar.finetune(0)  # evicts candidate 1 (max_loaded=1)
    pred_1 = ar.algo(1).predict(s0)  # reloaded from ft_1.d3
    ar.finetune(1)
    assert ar.checkpoint(1) == 2 and ar.latest_checkpoint(1) == 2
    pred_2 = ar.algo(1).predict(s0)
    ev_2 = ar.evaluate(1)

    # a fresh arena (a resumed run) restores ft_1 and continues to the same ft_2
    again = _arena(pool, pendulum_ds, 10_000, out=work)
    again.restore(1, 1)
    assert again.checkpoint(1) == 1
    np.testing.assert_array_equal(again.algo(1).predict(s0), pred_1)
    assert again.algo(1).grad_step == 30 + 70
    n_buf = again._state(1).buffer.transition_count
    assert (
        n_buf
        == pendulum_ds.transition_count
        + json.loads((work / "ReBRAC-t" / "ft_1.json").read_text())["n_online_transitions"]
    )
    again.finetune(1)
    np.testing.assert_array_equal(again.algo(1).predict(s0), pred_2)
    assert again.evaluate(1).estimate == ev_2.estimate
    assert again.env_steps == again.ledger.spent == 70 + 60

    # export is a d3rlpy-loadable copy
    dst = again.export(1, 2, tmp_path / "best.d3")
    np.testing.assert_array_equal(d3rlpy.load_learnable(str(dst)).predict(s0), pred_2)
    with pytest.raises(O2OError, match="not on disk"):
        again.restore(0, 5)
    with pytest.raises(O2OError, match="does not exist"):
        again.export(0, 9, tmp_path / "x.d3")


def test_foreign_older_or_damaged_online_buffers_are_refused(pool, pendulum_ds, tmp_path):
    """Issue 22.10: a foreign ft_j.buffer.h5 ended in a KeyError traceback at resume, an older
    one swapped in was resumed on silently; ft_j.json now records the buffer's sha256."""
    import shutil

    import h5py

    out_dir, specs = pool
    work = tmp_path / "run"
    for s in specs:
        shutil.copytree(out_dir / s.name, work / s.name, ignore=shutil.ignore_patterns("ft_*"))
    ar = _arena(pool, pendulum_ds, 10_000, out=work)
    ar.finetune(0)
    ar.finetune(0)
    folder = work / "IQL-t"
    b1, b2 = folder / "ft_1.buffer.h5", folder / "ft_2.buffer.h5"
    assert json.loads((folder / "ft_2.json").read_text())["buffer_sha256"]
    good = b2.read_bytes()

    def restore_fails(needle):
        with pytest.raises(O2OError, match=needle) as e:
            _arena(pool, pendulum_ds, 10_000, out=work).restore(0, 2)
        assert "\n" not in str(e.value) and "ft_2.buffer.h5" in str(e.value)

    shutil.copyfile(b1, b2)  # an older buffer swapped in
    restore_fails("differs from the one recorded in ft_2.json")
    b2.unlink()
    restore_fails("no such file")
    with h5py.File(b2, "w") as f:  # a foreign HDF5 file
        f["x"] = np.zeros(3)
    restore_fails("differs from the one recorded")
    # a record without the sha256 (an older o2o-select's): the content is still checked
    meta = json.loads((folder / "ft_2.json").read_text())
    meta.pop("buffer_sha256")
    (folder / "ft_2.json").write_text(json.dumps(meta))
    restore_fails("not a d3rlpy episode file")
    b2.write_bytes(good)
    meta["n_online_transitions"] += 1
    (folder / "ft_2.json").write_text(json.dumps(meta))
    restore_fails("its record")
    meta["n_online_transitions"] -= 1
    (folder / "ft_2.json").write_text(json.dumps(meta))
    _arena(pool, pendulum_ds, 10_000, out=work).restore(0, 2)


def test_arena_input_errors(pool, pendulum_ds, tmp_path, tiny_spec):
    with pytest.raises(O2OError, match="no pretrained checkpoint"):
        LiveArena(
            [tiny_spec("ghost", "IQL")],
            pendulum_ds,
            "Pendulum-v1",
            tmp_path,
            finetune_steps=10,
            eval_steps=10,
            ledger=BudgetLedger(10),
            seed=0,
            ope=[0.0],
        )
    with pytest.raises(O2OError, match="no OPE result"):
        _arena(pool, pendulum_ds, 10, ope=None)
    with pytest.raises(O2OError, match="finetune_steps"):
        _arena(pool, pendulum_ds, 10, finetune_steps=0)


def test_all_paper_algorithms_finetune(tmp_path, pendulum_ds, tiny_spec):
    bounds = env_action_bounds(make_env("Pendulum-v1"))
    specs = [tiny_spec("AWAC-t", "AWAC"), tiny_spec("CalQL-t", "CalQL")]
    for s in specs:
        pretrain(s, pendulum_ds, 10, tmp_path, seed=0, action_bounds=bounds)
    ar = LiveArena(
        specs,
        pendulum_ds,
        "Pendulum-v1",
        tmp_path,
        finetune_steps=40,
        eval_steps=EP,
        ledger=BudgetLedger(180),
        seed=0,
        ope=[0.0, 0.0],
        env_kwargs=ENV_KW,
    )
    for i in range(2):
        ar.finetune(i)
        assert np.isfinite(ar.evaluate(i).estimate) and not ar.needs_explorer(i)
    assert ar.env_steps == ar.ledger.spent == 180


def test_dangling_one_row_episode_is_dropped():
    from d3rlpy.dataset import InfiniteBuffer, ReplayBuffer

    from o2o_select.rl.live import _drop_dangling_row

    env = make_env("Pendulum-v1", 0)
    buf = ReplayBuffer(InfiniteBuffer(), env=env)
    buf.append(np.zeros(3, np.float32), np.zeros(1, np.float32), 0.0)
    buf.clip_episode(False)  # d3rlpy keeps the lone row open
    assert buf._writer._active_episode.size() == 1
    _drop_dangling_row(buf)
    assert buf._writer._active_episode.size() == 0 and buf.transition_count == 0
