"""`o2o demo` and `o2o evaluate`, with the demo shrunk to test size."""

import json

import pytest

import o2o_select.cli.demo as demo_cli
from o2o_select.cli import main, versions
from o2o_select.experiments.live_run import OnlineConfig, RunConfig
from o2o_select.experiments.offline import OfflineConfig


def test_demo_config_is_the_paper_grid_at_small_scale():
    cfg = demo_cli.demo_config()
    assert cfg.offline.pool is None  # the 16-candidate grid
    from o2o_select.core.strategies import RECOMMENDED

    # recommended beside ours and FT; run once, under its alias, when it is one of them
    assert cfg.online.strategies[0] == "recommended"
    assert set(cfg.online.strategies[1:]) == {"ours", "ft"} - {RECOMMENDED}
    assert cfg.online.forecast.pseudo_observations == 5 and cfg.online.forecast.simulations == 100
    assert cfg.online.budget // (cfg.online.finetune_steps + cfg.online.eval_steps) >= 8


def test_demo_end_to_end_tiny(tmp_path, monkeypatch, capsys):
    pool = tmp_path / "pool.toml"
    pool.write_text(
        '[[candidates]]\nname = "iql"\nalgo = "IQL"\nhidden_units = [16, 16]\nbatch_size = 16\n'
        '[[candidates]]\nname = "awac"\nalgo = "AWAC"\nhidden_units = [16, 16]\nbatch_size = 16\n'
    )
    tiny = RunConfig(
        OfflineConfig(
            env="Pendulum-v1",
            dataset="random",
            dataset_size=800,
            pool=str(pool),
            pretrain_steps=20,
            ope_steps=20,
            fqe_hidden=(16, 16),
        ),
        OnlineConfig(
            budget=800,
            strategies=("recommended", "ours", "oe", "ft"),
            finetune_steps=200,
            eval_steps=200,
        ),
    )
    monkeypatch.setattr(demo_cli, "demo_config", lambda: tiny)
    monkeypatch.setattr(demo_cli, "DEMO_VERIFY_EPISODES", 2)
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--workers", "1"]) == 0
    text = capsys.readouterr().out
    assert "independent check" in text and "demo wall time" in text
    assert "machine: " in text and "parallel tasks" in text and "d3rlpy 2.8.1" in text
    rep = json.loads((out / "report.json").read_text())
    assert rep["machine"]["workers"] == 1 and rep["machine"]["cpus"] >= 1
    assert rep["machine"]["versions"]["o2o-select"] == versions()["o2o-select"]
    assert {k: v["episodes"] for k, v in rep["independent_check"].items()} == {
        "recommended": 2,
        "ours": 2,
        "oe": 2,
        "ft": 2,
    }
    assert set(rep["strategies"]) == {"recommended", "ours", "oe", "ft"}
    assert rep["strategy"] == "recommended" and rep["spent"] <= 800
    # a demo folder resumes like any run
    assert main(["run", "--resume", str(out)]) == 0
    # and its policy evaluates independently
    assert (
        main(["evaluate", str(out / "policy.d3"), "--env", "Pendulum-v1", "--episodes", "1"]) == 0
    )
    # any policy in Pi can be exported afterwards
    h = rep["history"][0]
    dst = tmp_path / "pi.d3"
    assert (
        main(
            [
                "export",
                str(out),
                "--candidate",
                h["candidate"],
                "--checkpoint",
                str(h["checkpoint"]),
                "-o",
                str(dst),
            ]
        )
        == 0
    )
    import d3rlpy

    assert d3rlpy.load_learnable(str(dst), device="cpu:0") is not None
    assert (
        main(
            [
                "export",
                str(out),
                "--candidate",
                h["candidate"],
                "--checkpoint",
                "99",
                "-o",
                str(tmp_path / "x.d3"),
            ]
        )
        == 2
    )
    assert (
        main(
            ["export", str(out), "--candidate", h["candidate"], "--checkpoint", "1", "-o", str(dst)]
        )
        == 2
    )  # never overwrites


@pytest.mark.parametrize(
    "args, needle",
    [
        (["evaluate", "/nonexistent/policy.d3", "--env", "Pendulum-v1"], "no such policy file"),
        (["evaluate", __file__, "--env", "Pendulum-v1", "--trust-pickle"], "not a d3rlpy policy"),
        (["evaluate", __file__, "--env", "Pendulum-v1"], "pass --trust-pickle"),
    ],
)
def test_evaluate_bad_input(capsys, args, needle):
    assert main(args) == 2
    assert needle in capsys.readouterr().err
