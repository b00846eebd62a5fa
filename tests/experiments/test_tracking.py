"""Trackers: what a selection logs is read back with TensorBoard's and MLflow's own readers."""

from __future__ import annotations

import warnings

import pytest

import o2o_select
from o2o_select.core.errors import ConfigError
from o2o_select.core.strategies import OursStep


def _selection(tmp_path, tracker, strategy="ours"):
    return o2o_select.create_selection(
        {"a": 1.0, "b": 2.0, "c": 0.5},
        behavior_value=0.0,
        budget=200,
        finetune_steps=10,
        eval_steps=10,
        strategy=strategy,
        seed=1,
        tracker=tracker,
        tracker_dir=tmp_path / tracker,
    )


def _drive(sel):
    """Answer every action with a curve that rises for candidate b; record what was logged."""
    expect = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while not isinstance(a := sel.ask(), o2o_select.Done):
            n = len(sel.history)
            value = 1.0 + (0.5 if a.name == "b" else -0.1) * a.checkpoint
            if a.kind == "finetune":
                sel.tell(a, o2o_select.FineTuneResult(a.steps, (value - 1.0,)))
                est = value - 1.0
            else:
                sel.tell(a, o2o_select.EvaluateResult(a.steps, [value, value + 0.2]))
                est = value + 0.1
            new = sel.history[n:]
            ucb = new[-1].max_ucb if new and isinstance(new[-1], OursStep) else None
            prev = expect[-1]["candidate"] if expect else a.candidate
            expect.append(
                {
                    "spent": sel.spent,
                    "estimate": est,
                    "ucb": ucb,
                    "candidate": a.candidate,
                    "switch": float(prev != a.candidate),
                }
            )
    return expect


def test_tensorboard_gets_every_step_and_the_selection(tmp_path):
    pytest.importorskip("torch.utils.tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    sel = _selection(tmp_path, "tensorboard")
    expect = _drive(sel)
    res = sel.result()
    ea = EventAccumulator(str(tmp_path / "tensorboard"))
    ea.Reload()
    spent = ea.Scalars("o2o/spent")
    assert [e.step for e in spent] == list(range(len(expect)))
    assert [e.value for e in spent] == [x["spent"] for x in expect]
    assert spent[-1].value == res.spent == 200
    est = ea.Scalars("o2o/estimate")
    assert [e.value for e in est] == pytest.approx([x["estimate"] for x in expect])
    assert [e.value for e in ea.Scalars("o2o/switch")] == [x["switch"] for x in expect]
    ucb = {e.step: e.value for e in ea.Scalars("o2o/ucb")}
    want = {k: x["ucb"] for k, x in enumerate(expect) if x["ucb"] is not None}
    assert want and ucb == pytest.approx(want)  # Algorithm 1's bound after each iteration
    assert (
        res.name in ea.Tensors("o2o/selected/text_summary")[0].tensor_proto.string_val[0].decode()
    )


def test_mlflow_file_store_gets_every_step_and_the_selection(tmp_path):
    pytest.importorskip("mlflow")
    from mlflow import MlflowClient

    sel = _selection(tmp_path, "mlflow", strategy="cover")
    expect = _drive(sel)
    res = sel.result()
    client = MlflowClient(tracking_uri=(tmp_path / "mlflow").resolve().as_uri())
    exp = client.get_experiment_by_name("o2o-select")
    (run,) = client.search_runs([exp.experiment_id])
    assert run.info.run_name == "cover" and run.info.status == "FINISHED"
    spent = client.get_metric_history(run.info.run_id, "o2o.spent")
    assert sorted((m.step, m.value) for m in spent) == [
        (k, float(x["spent"])) for k, x in enumerate(expect)
    ]
    switch = client.get_metric_history(run.info.run_id, "o2o.switch")
    assert sorted((m.step, m.value) for m in switch) == [
        (k, x["switch"]) for k, x in enumerate(expect)
    ]
    assert run.data.params["selected"] == res.name
    assert run.data.params["spent"] == str(res.spent)


def test_an_unknown_tracker_is_refused_in_one_line(tmp_path):
    with pytest.raises(
        ConfigError, match="^unknown tracker 'wandb'; choose from tensorboard, mlflow$"
    ):
        _selection(tmp_path, "wandb")
