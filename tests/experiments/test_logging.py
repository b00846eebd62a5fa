"""One o2o_select logger: progress lines on stderr by default, set_verbosity, hand-off."""

from __future__ import annotations

import logging

import pytest

import o2o_select
from o2o_select.experiments import live_run


@pytest.fixture
def restore():
    yield
    o2o_select.logging.enable_default_handler()
    o2o_select.logging.set_verbosity(logging.INFO)


def test_progress_lines_go_to_the_current_stderr_as_bare_lines(capsys, restore):
    live_run._log("[ours] a progress line")
    assert capsys.readouterr().err == "[ours] a progress line\n"


def test_set_verbosity_silences_and_restores(capsys, restore):
    o2o_select.logging.set_verbosity(logging.WARNING)
    assert o2o_select.logging.get_verbosity() == logging.WARNING
    live_run._log("hidden")
    assert capsys.readouterr().err == ""
    o2o_select.logging.set_verbosity(logging.INFO)
    live_run._log("shown")
    assert capsys.readouterr().err == "shown\n"


def test_disabled_default_handler_hands_records_to_the_application(capsys, caplog, restore):
    o2o_select.logging.disable_default_handler()
    with caplog.at_level(logging.INFO):
        live_run._log("to the root logger")
    assert capsys.readouterr().err == ""
    recs = [r for r in caplog.records if r.getMessage() == "to the root logger"]
    assert recs and {(r.name, r.levelno) for r in recs} == {
        ("o2o_select.experiments.live_run", logging.INFO)
    }


def test_only_o2o_select_loggers_are_made():
    with pytest.raises(ValueError, match="not under 'o2o_select'"):
        o2o_select.logging.get_logger("optuna")


def test_verbosity_block_restores_and_gates_progress_bars(restore):
    assert o2o_select.logging.progress_enabled()
    with o2o_select.logging.verbosity(logging.WARNING):
        assert not o2o_select.logging.progress_enabled()
        with o2o_select.logging.verbosity(None):  # None: left as it is
            assert o2o_select.logging.get_verbosity() == logging.WARNING
    assert o2o_select.logging.get_verbosity() == logging.INFO
    assert o2o_select.logging.progress_enabled()


def test_task_status_lines_follow_the_verbosity(capsys, restore):
    from o2o_select.rl.scale import ScaleConfig, map_tasks

    assert map_tasks(dict, [{"a": 1}], ScaleConfig(workers=1), label="t") == [{"a": 1}]
    assert capsys.readouterr().err.startswith("[t] 1/1 done (")
    with o2o_select.logging.verbosity(logging.WARNING):
        map_tasks(dict, [{"a": 1}], ScaleConfig(workers=1), label="t")
    assert capsys.readouterr().err == ""
    map_tasks(dict, [{"a": 1}], ScaleConfig(workers=1), label="t", progress=False)
    assert capsys.readouterr().err == ""


def test_a_ray_worker_runs_at_its_submitters_verbosity(restore):
    from o2o_select.rl import scale

    # _call is what a Ray worker runs: the submitting process's level comes with the task.
    assert scale._call(o2o_select.logging.progress_enabled, {}, logging.WARNING) == (True, False)
    assert scale._call(o2o_select.logging.progress_enabled, {}, logging.INFO) == (True, True)


@pytest.mark.parametrize("quiet", [False, True])
def test_quiet_cli_writes_no_progress_lines(tmp_path, capsys, restore, quiet):
    from pathlib import Path

    from o2o_select.cli import main

    tiny = Path(__file__).resolve().parents[2] / "configs" / "tiny.toml"
    args = ["experiment", str(tiny), "--out", str(tmp_path / "x"), "--report-only"]
    assert main(args + ["-q"] * quiet) == 0
    out = capsys.readouterr()
    assert out.out.strip().endswith("results.md")
    assert ("[report]" in out.err) is not quiet
    assert o2o_select.logging.get_verbosity() == logging.INFO  # -q is undone after the command


def test_status_lines_of_long_loops_are_records_too(capsys, restore):
    from o2o_select.rl.pool.progress import StatusLine

    line = StatusLine(total=4, desc="FQE", interval=0.0)
    line.update(2)
    assert capsys.readouterr().err.startswith("[FQE] 2/4 (50%) ")
    with o2o_select.logging.verbosity(logging.WARNING):
        line.update()
    assert capsys.readouterr().err == ""


def test_what_a_quiet_run_still_shows_is_a_warning(capsys, restore):
    from o2o_select.experiments import stages

    with o2o_select.logging.verbosity(logging.WARNING):
        stages._log("[experiment] a progress line")
        stages._warn("[experiment] out.bin: does not match its recorded sha256")
    assert capsys.readouterr().err == "[experiment] out.bin: does not match its recorded sha256\n"
