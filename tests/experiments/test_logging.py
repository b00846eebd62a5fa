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
