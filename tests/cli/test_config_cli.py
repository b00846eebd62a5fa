"""``o2o run --config``, ``o2o config show`` and the run config as the one home of defaults."""

from __future__ import annotations

import json
import tomllib
import typing
from dataclasses import fields
from pathlib import Path

import pytest

from o2o_select.cli import main
from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.core.strategies import CoverConfig
from o2o_select.experiments.offline import OfflineConfig
from o2o_select.experiments.runconfig import (
    OnlineConfig,
    RunConfig,
    differences,
    load_run_toml,
)


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _filled_template(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(["config", "show", *args]) == 0
    text = capsys.readouterr().out
    text = text.replace("# env = ...", 'env = "Pendulum-v1"  #').replace(
        "# dataset = ...", 'dataset = "medium"  #'
    )
    return text.replace("# budget = ...", "budget = 8000  #")


def test_the_template_loads_back_to_the_defaults(capsys, tmp_path):
    f = tmp_path / "run.toml"
    f.write_text(_filled_template(capsys))
    cfg = load_run_toml(f)
    assert cfg == RunConfig(
        OfflineConfig(env="Pendulum-v1", dataset="medium"), OnlineConfig(budget=8000)
    )


def test_show_strategy_writes_its_settings_table_with_the_class_defaults(capsys, tmp_path):
    f = tmp_path / "run.toml"
    f.write_text(_filled_template(capsys, "--strategy", "cover"))
    raw = tomllib.loads(f.read_text())
    assert raw["strategy"]["cover"] == {
        "shortlist": 0,
        "min_commit": 1,
        "check_every": 4,
        "lcb": 1.0,
    }
    cfg = load_run_toml(f)
    assert cfg.online.strategies == ("cover",)
    assert cfg.online.strategy_config("cover") == CoverConfig()


def test_show_strategy_leaves_out_code_only_fields_and_refuses_them(capsys, tmp_path):
    """ours-repaired's ``forecaster`` is a Python object: not written, and refused in a file."""
    from o2o_select.core.strategies import RepairedConfig

    f = tmp_path / "run.toml"
    f.write_text(_filled_template(capsys, "--strategy", "ours-repaired"))
    raw = tomllib.loads(f.read_text())
    assert "forecaster" not in raw["strategy"]["ours-repaired"]
    cfg = load_run_toml(f)
    assert cfg.online.strategy_config("ours-repaired") == RepairedConfig()
    assert "forecaster" not in cfg.to_dict()["strategy"]["ours-repaired"]
    f.write_text(f.read_text() + "forecaster = 3\n")
    assert main(["config", "show", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "[strategy.ours-repaired] forecaster: not a config-file key" in err


def test_show_strategy_without_settings_says_so(capsys):
    assert main(["config", "show", "--strategy", "ours"]) == 0
    out = capsys.readouterr().out
    assert "# strategy ours has no settings of its own; its settings are [online.forecast]'s" in out


def test_show_of_a_toml_file_round_trips_its_settings(tmp_path, capsys):
    f = tmp_path / "run.toml"
    f.write_text(
        '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\nhidden_units = [64, 64]\n'
        '[online]\nbudget = 4000\nstrategies = ["cover", "oe"]\n'
        "[online.forecast]\nquantile = 90\n[strategy.cover]\nshortlist = 4\n"
    )
    cfg = load_run_toml(f)
    assert cfg.online.forecast.quantile == 90.0 and cfg.offline.hidden_units == (64, 64)
    assert cfg.online.strategy_config("cover") == CoverConfig(shortlist=4)
    assert cfg.online.strategy_config("oe") is None
    assert main(["config", "show", str(f)]) == 0
    again = tmp_path / "again.toml"
    again.write_text(capsys.readouterr().out)
    assert load_run_toml(again) == cfg


def test_options_override_the_file_and_the_file_overrides_defaults(tmp_path):
    from o2o_select.cli.run import OPTIONS

    f = tmp_path / "run.toml"
    f.write_text(
        '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\nseed = 3\n[online]\nbudget = 4000\n'
    )
    params = {p: None for p in ("env", "dataset", "seed")} | {"budget": 6000, "hidden": "32,32"}
    cfg = load_run_toml(f, OPTIONS.overrides(params))
    assert cfg.online.budget == 6000 and cfg.offline.seed == 3
    assert cfg.offline.hidden_units == (32, 32) and cfg.online.eval_steps == 10_000


@pytest.mark.parametrize(
    ("text", "extra", "needle"),
    [
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\nsede = 1\n[online]\nbudget = 1\n',
            [],
            "[offline] sede: unknown key",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = "a lot"\n',
            [],
            "[online] budget: must be an integer, got 'a lot'",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 100\n'
            "[strategy.cover]\nshortlist = 2\n",
            [],
            "[strategy.cover]: 'cover' is not one of",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 100\n'
            'strategies = ["cover"]\n[strategy.cover]\nlcb = -1\n',
            [],
            "[strategy.cover] lcb",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 100\n',
            ["--budget", "0"],
            "--budget: must be a positive integer, got 0",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 100\n',
            ["--quantile", "100"],
            "--quantile: must be in (0, 100), got 100.0",
        ),
        ("[offline\n", [], "not valid TOML"),
    ],
)
def test_a_bad_config_file_is_refused_in_one_line_before_any_work(
    tmp_path, capsys, text, extra, needle
):
    f = tmp_path / "run.toml"
    f.write_text(text)
    out = tmp_path / "out"
    assert main(["run", "--config", str(f), "--out", str(out), *extra]) == 2
    line = _err(capsys)
    assert needle in line
    assert not out.exists()


def _stored_run(tmp_path: Path) -> tuple[Path, RunConfig]:
    cfg = RunConfig(
        OfflineConfig(env="Pendulum-v1", dataset="random", hidden_units=(64, 64)),
        OnlineConfig(budget=1000, strategies=("cover",), settings={"cover": {"shortlist": 2}}),
    )
    d = tmp_path / "run"
    d.mkdir()
    (d / "config.json").write_text(json.dumps(cfg.to_dict()))
    return d, cfg


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--hidden", "32,32"], "offline.hidden_units: stored [64, 64], given [32, 32]"),
        (["--budget", "2000"], "online.budget: stored 1000, given 2000"),
        (["--strategy", "oe"], "online.strategies: stored ['cover'], given ['oe']"),
        (["--config", "FILE"], "strategy.cover.shortlist: stored 2, given 3"),
    ],
)
def test_resume_refuses_any_option_or_file_key_that_differs(tmp_path, capsys, args, needle):
    d, _ = _stored_run(tmp_path)
    f = tmp_path / "run.toml"
    f.write_text('[offline]\nenv = "Pendulum-v1"\n[strategy.cover]\nshortlist = 3\n')
    args = [str(f) if a == "FILE" else a for a in args]
    assert main(["run", "--resume", str(d), *args]) == 2
    line = _err(capsys)
    assert "--resume: the run's configuration cannot change" in line and needle in line


def test_config_json_round_trips_with_strategy_settings(tmp_path):
    d, cfg = _stored_run(tmp_path)
    from o2o_select.experiments.live_run import load_run_config

    assert load_run_config(d) == cfg
    assert differences(cfg, {"online": {"budget": 1000}, "format": "x"}) == []


def test_a_run_without_strategy_settings_keeps_its_config_json_layout():
    cfg = RunConfig(OfflineConfig(env="Pendulum-v1", dataset="random"), OnlineConfig(budget=100))
    assert set(cfg.to_dict()) == {"offline", "online", "format"}
    assert "settings" not in cfg.to_dict()["online"]
    # [offline] stays flat and in its order although PoolSettings declares the pool keys
    assert list(cfg.to_dict()["offline"]) == [
        *("env", "dataset", "seed", "dataset_size", "sac_steps", "sac_hidden", "pool"),
        *("hidden_units", "batch_size", "pretrain_steps", "ope_steps", "fqe_hidden", "ope_key"),
    ]


def test_every_config_key_has_an_option_whose_default_is_the_dataclass_one():
    import typer.main

    from o2o_select.cli import _register, app
    from o2o_select.cli.run import RUN_OPTIONS

    _register()
    tables = (
        ("offline", OfflineConfig),
        ("online", OnlineConfig),
        ("online.forecast", ForecastSettings),
    )
    keys = {
        (t, f.name)
        for t, cls in tables
        for f in fields(cls)
        if f.name not in ("settings", "forecast")
    }
    assert set(RUN_OPTIONS.values()) == keys
    cmd = typer.main.get_command(app).commands["run"]  # type: ignore[attr-defined]
    params = {p.name: p for p in cmd.params}
    for param in RUN_OPTIONS:
        assert params[param].default is None, param  # the default lives in the dataclass


# -- o2o bank build --config -------------------------------------------------------------
def _capture_build(monkeypatch: pytest.MonkeyPatch) -> list:
    import o2o_select.experiments.bankbuild as bb

    seen: list = []
    monkeypatch.setattr(bb, "build_bank", lambda cfg, *a, **k: seen.append(cfg))
    return seen


def test_bank_build_config_file_and_options_give_the_same_config(tmp_path, monkeypatch):
    from o2o_select.experiments.bankbuild import BankBuildConfig, BankConfig

    seen = _capture_build(monkeypatch)
    f = tmp_path / "build.toml"
    f.write_text(
        '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\npretrain_steps = 50\n'
        "[bank]\niterations = 2\neval_episodes = 3\nexplore_std = 0.2\n"
    )
    out = str(tmp_path / "b.json.gz")
    assert main(["bank", "build", "--config", str(f), "-o", out, "-M", "4"]) == 0
    assert (
        main(
            [
                "bank",
                "build",
                "--env",
                "Pendulum-v1",
                "--dataset",
                "random",
                "--pretrain-steps",
                "50",
                "-J",
                "2",
                "-M",
                "4",
                "-o",
                out,
            ]
        )
        == 0
    )
    from_file, from_options = seen
    assert from_file.bank.eval_episodes == 4 and from_file.bank.explore_std == 0.2  # -M over it
    assert from_file.offline == from_options.offline
    assert from_options.bank.finetune_steps == BankConfig.finetune_steps  # the one default
    assert BankBuildConfig.from_dict(from_file.to_tables()) == from_file


def test_bank_build_without_j_and_m_uses_the_shared_defaults(tmp_path, monkeypatch):
    """``-J`` / ``-M`` were required; now ``[bank]``'s defaults (those of ``o2o experiment``)."""
    from o2o_select.experiments.bankbuild import BankConfig
    from o2o_select.experiments.expconfig import ExperimentConfig, SuiteConfig

    seen = _capture_build(monkeypatch)
    args = ["bank", "build", "--env", "Pendulum-v1", "--dataset", "random"]
    assert main([*args, "-o", str(tmp_path / "b.json.gz")]) == 0
    experiment = ExperimentConfig(name="x", suite=SuiteConfig(envs=("Pendulum-v1",)))
    assert seen[0].bank == BankConfig() == experiment.bank
    assert (BankConfig.iterations, BankConfig.eval_episodes) == (32, 10)  # the paper's J, M


def test_one_bank_table_serves_bank_build_and_experiment(tmp_path, monkeypatch):
    """The same ``[bank]`` table means the same :class:`BankConfig` in both commands."""
    from o2o_select.experiments.bankbuild import BankConfig
    from o2o_select.experiments.expconfig import ExperimentConfig, load_config

    bank = (
        "[bank]\niterations = 4\neval_episodes = 3\nfinetune_steps = 250\neval_steps = 300\n"
        "explore_std = 0.2\nprobe_states = 8\n"
    )
    exp = tmp_path / "e.toml"
    exp.write_text(
        'name = "e"\n[suite]\nenvs = ["Pendulum-v1"]\n[replay]\nbudgets = [1000]\n' + bank
    )
    build = tmp_path / "b.toml"
    build.write_text('[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n' + bank)
    seen = _capture_build(monkeypatch)
    assert main(["bank", "build", "--config", str(build), "-o", str(tmp_path / "b.json")]) == 0
    from_experiment = load_config(exp).bank
    assert typing.get_type_hints(ExperimentConfig)["bank"] is BankConfig
    assert type(from_experiment) is BankConfig and seen[0].bank == from_experiment
    assert from_experiment == BankConfig(4, 3, 250, 300, 0.2, 8)


@pytest.mark.parametrize(
    ("text", "extra", "needle"),
    [
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[bank]\niterations = 2\n'
            "eval_episodes = 2\nj = 3\n",
            [],
            "[bank] j: unknown key",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[bank]\nprobe_states = 2000\n',
            [],
            "[bank] probe_states: at most 1024",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[bank]\nexplore_std = -1\n',
            [],
            "[bank] explore_std: must be a finite number >= 0, got -1.0",
        ),
        (
            '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[bank]\niterations = 2\n'
            "eval_episodes = 2\n",
            ["-J", "0"],
            "--iterations: must be a positive integer, got 0",
        ),
        ("[online]\nbudget = 3\n", [], "unknown table 'online'"),
    ],
)
def test_bad_bank_build_config_is_refused_in_one_line(
    tmp_path, capsys, monkeypatch, text, extra, needle
):
    seen = _capture_build(monkeypatch)
    f = tmp_path / "build.toml"
    f.write_text(text)
    assert main(["bank", "build", "--config", str(f), "-o", str(tmp_path / "b.json"), *extra]) == 2
    assert needle in _err(capsys) and not seen


def test_bad_config_values_are_value_errors_too():
    from o2o_select.core.errors import ConfigError

    with pytest.raises(ValueError, match="unknown strategy 'nope'") as e:
        OnlineConfig(budget=100, strategies=("nope",))
    assert isinstance(e.value, ConfigError)


# -- o2o dataset make --config -------------------------------------------------------------
def _capture_make(monkeypatch: pytest.MonkeyPatch) -> list:
    import o2o_select.rl.datasets as ds

    seen: list = []
    monkeypatch.setattr(ds, "make_datasets", lambda env, kinds, **kw: seen.append(kw) or {})
    return seen


def test_dataset_make_reads_the_experiment_configs_dataset_table(tmp_path, monkeypatch):
    from o2o_select.rl.datasets import DatasetConfig

    seen = _capture_make(monkeypatch)
    f = tmp_path / "d.toml"
    f.write_text("[dataset]\nn_transitions = 600\nsac_steps = 300\nsnapshots = 3\n")
    out = str(tmp_path / "x.hdf5")
    assert (
        main(
            [
                "dataset",
                "make",
                "Pendulum-v1",
                "medium",
                "-o",
                out,
                "--config",
                str(f),
                "--snapshots",
                "4",
                "-q",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "dataset",
                "make",
                "Pendulum-v1",
                "medium",
                "-o",
                out,
                "-n",
                "600",
                "--sac-steps",
                "300",
                "--snapshots",
                "4",
                "-q",
            ]
        )
        == 0
    )
    from_file, from_options = seen
    assert from_file == from_options
    assert from_file["n_snapshots"] == 4 and from_file["n_transitions"] == 600
    assert from_file["batch_size"] == DatasetConfig.sac_batch_size  # the one default


@pytest.mark.parametrize(
    ("text", "extra", "needle"),
    [
        ("[dataset]\nn_transitions = 600\nsnapshot = 3\n", [], "[dataset] snapshot: unknown key"),
        ("[pool]\nalgos = ['IQL']\n", [], "unknown table 'pool'"),
        ("[dataset]\n", ["-n", "0"], "--n-transitions: must be a positive integer, got 0"),
    ],
)
def test_bad_dataset_recipe_is_refused_in_one_line(
    tmp_path, capsys, monkeypatch, text, extra, needle
):
    seen = _capture_make(monkeypatch)
    f = tmp_path / "d.toml"
    f.write_text(text)
    out = str(tmp_path / "x.hdf5")
    assert (
        main(["dataset", "make", "Pendulum-v1", "random", "-o", out, "--config", str(f), *extra])
        == 2
    )
    assert needle in _err(capsys) and not seen


def test_show_recommended_prints_the_settings_it_runs_with(capsys):
    from dataclasses import asdict

    from o2o_select.core.strategies import RECOMMENDED_CONFIG

    assert main(["config", "show", "--strategy", "recommended"]) == 0
    raw = tomllib.loads(capsys.readouterr().out.replace("# env = ...", 'env = "x"  #'))
    if RECOMMENDED_CONFIG is None:
        assert "strategy" not in raw
    else:
        assert raw["strategy"]["recommended"] == asdict(RECOMMENDED_CONFIG)


# -- [online.forecast]: the forecast keys as a nested table (format o2o-run/2) -------------
def _forecast_run() -> RunConfig:
    return RunConfig(
        OfflineConfig(env="Pendulum-v1", dataset="random"),
        OnlineConfig(
            budget=1000,
            strategies=("ours", "cover"),
            forecast=ForecastSettings(quantile=90.0, model="ar1-const", standardize=False),
            settings={"cover": {"shortlist": 2}},
        ),
    )


def test_the_forecast_table_round_trips_toml_to_config_to_toml(tmp_path, capsys):
    cfg = _forecast_run()
    text = cfg.to_toml()
    assert '[online.forecast]\npseudo_observations = 5\nmodel = "ar1-const"\n' in text
    assert "quantile = 90.0" in text and "quantile" not in text.split("[online.forecast]")[0]
    f = tmp_path / "run.toml"
    f.write_text(text)
    again = load_run_toml(f)
    assert again == cfg and again.online.forecast.quantile == 90.0
    assert again.to_toml() == text
    assert cfg.to_dict()["online"]["forecast"]["model"] == "ar1-const"  # config.json's layout
    assert main(["config", "show", str(f)]) == 0
    shown = capsys.readouterr().out
    assert shown.split("\n", 1)[1] == text  # after the "# effective run config" line


def test_a_bad_forecast_value_names_the_nested_table(tmp_path):
    from o2o_select.core.errors import O2OError

    f = tmp_path / "run.toml"
    base = '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 100\n'
    for body, needle in [
        ("[online.forecast]\nquantile = 100\n", r"\[online\.forecast\] quantile must be in"),
        ("[online.forecast]\nsimulations = 'x'\n", r"\[online\.forecast\] simulations: must be"),
        ("[online.forecast]\nquantil = 9\n", r"\[online\.forecast\] quantil: unknown key"),
    ]:
        f.write_text(base + body)
        with pytest.raises(O2OError, match=rf"^{f}: {needle}"):
            load_run_toml(f)


def _old_format_run(tmp_path: Path) -> Path:
    """A run folder whose config.json is format o2o-run/1 (forecast keys flat in online)."""
    d = tmp_path / "old"
    d.mkdir()
    old = _forecast_run().to_dict()
    old["format"] = "o2o-run/1"
    old["online"].update(old["online"].pop("forecast"))
    (d / "config.json").write_text(json.dumps(old))
    return d


def test_a_run_folder_of_format_1_is_refused_at_resume_in_one_line(tmp_path, capsys):
    d = _old_format_run(tmp_path)
    assert main(["run", "--resume", str(d)]) == 2
    line = _err(capsys)
    assert line.startswith(f"error: {d / 'config.json'}: format 'o2o-run/1' is an older")
    assert "this one reads 'o2o-run/2'" in line and "to [online.forecast]" in line
    assert "start the run again" in line
    assert main(["config", "show", str(d)]) == 2
    assert "format 'o2o-run/1'" in _err(capsys)


def test_a_config_file_of_format_1_is_refused_saying_what_to_move(tmp_path, capsys):
    f = tmp_path / "old.toml"
    f.write_text(
        'format = "o2o-run/1"\n[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n'
        "[online]\nbudget = 100\nquantile = 90.0\n"
    )
    out = tmp_path / "out"
    assert main(["run", "--config", str(f), "--out", str(out)]) == 2
    line = _err(capsys)
    assert line == (
        f"error: {f}: format 'o2o-run/1' is an older o2o-select's, this one reads 'o2o-run/2': "
        "its forecast keys (pseudo_observations, model, simulations, quantile, max_root, "
        "unfittable, standardize) moved from [online] to [online.forecast]; move them there "
        'and set format = "o2o-run/2"'
    )
    f.write_text(f.read_text().replace('format = "o2o-run/1"\n', ""))  # no format line
    assert main(["run", "--config", str(f), "--out", str(out)]) == 2
    assert "[online] quantile: a forecast key, [online.forecast]'s since" in _err(capsys)
    assert not out.exists()


def test_a_forecast_option_overrides_its_nested_key_and_keeps_the_files_others(
    tmp_path, monkeypatch
):
    import o2o_select.cli.run as run_cli
    import o2o_select.experiments.live_run as live

    seen: list[RunConfig] = []
    monkeypatch.setattr(run_cli, "_quiet", lambda: None)
    monkeypatch.setattr(run_cli, "_finish", lambda report, run_dir: None)
    monkeypatch.setattr(live, "run", lambda cfg, *a, **k: seen.append(cfg) or {})
    f = tmp_path / "run.toml"
    f.write_text(
        '[offline]\nenv = "Pendulum-v1"\ndataset = "random"\n[online]\nbudget = 4000\n'
        "[online.forecast]\nsimulations = 50\nquantile = 80\n"
    )
    args = ["run", "--config", str(f), "--out", str(tmp_path / "o"), "--quantile", "90"]
    assert main([*args, "--raw-series"]) == 0
    (cfg,) = seen
    assert cfg.online.forecast == ForecastSettings(simulations=50, quantile=90.0, standardize=False)
    assert cfg.online.ours_config().forecaster.quantile == 90.0


def test_resume_refuses_a_forecast_option_that_differs_naming_the_nested_key(tmp_path, capsys):
    d, _ = _stored_run(tmp_path)
    assert main(["run", "--resume", str(d), "--quantile", "90"]) == 2
    assert "online.forecast.quantile: stored 95.0, given 90.0" in _err(capsys)
    from o2o_select.experiments.live_run import load_run_config

    stored = load_run_config(d)
    assert differences(stored, {"online": {"forecast": {"quantile": 95.0}}}) == []


def test_resume_with_a_format_1_config_file_names_the_format_not_a_key_diff(tmp_path, capsys):
    d, _ = _stored_run(tmp_path)
    f = tmp_path / "old.toml"
    f.write_text('format = "o2o-run/1"\n[online]\nbudget = 1000\nquantile = 95.0\n')
    assert main(["run", "--resume", str(d), "--config", str(f)]) == 2
    line = _err(capsys)
    assert line.startswith(f"error: {f}: format 'o2o-run/1' is an older o2o-select's")
    assert "move them there" in line and "cannot change" not in line
