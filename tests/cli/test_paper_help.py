"""Every ``(paper: ...)`` in a help string is read from the constant it names, never typed."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import o2o_select.cli
from o2o_select.core.arena import PAPER_EVAL_STEPS, PAPER_FINETUNE_STEPS
from o2o_select.core.forecast_settings import PAPER_KEYS, ForecastSettings
from o2o_select.experiments.offline import OfflineConfig

#: Bozkurt et al., Section 4 and Algorithm 1: what each option's help must call the paper's.
PAPER_SECTION_4 = {
    "--pseudo-obs": 5,
    "--model": "ar2-arch1",
    "--simulations": 100,
    "--quantile": 95,
    "--pretrain-steps": 200_000,
    "--finetune-steps": 10_000,
    "--eval-steps": 10_000,
}
#: The constant each option's paper value is read from (its one home).
HOMES = {
    "--pseudo-obs": ForecastSettings.pseudo_observations,
    "--model": ForecastSettings.model,
    "--simulations": ForecastSettings.simulations,
    "--quantile": ForecastSettings.quantile,
    "--pretrain-steps": OfflineConfig.pretrain_steps,
    "--finetune-steps": PAPER_FINETUNE_STEPS,
    "--eval-steps": PAPER_EVAL_STEPS,
}
_FORECAST = {"--pseudo-obs", "--model", "--simulations", "--quantile"}


def _paper_values(command: str) -> dict[str, str]:
    """``--option -> the text after "paper: "`` of each option of ``o2o COMMAND``."""
    import typer.main

    o2o_select.cli._register()
    cmd = typer.main.get_command(o2o_select.cli.app).commands[command]  # type: ignore[attr-defined]
    out = {}
    for p in cmd.params:
        m = re.search(r"\(paper: ([^)]+)\)", getattr(p, "help", None) or "")
        if m is not None:
            out[max(p.opts, key=len)] = m.group(1)
    return out


@pytest.mark.parametrize(
    ("command", "options"),
    [("run", set(PAPER_SECTION_4)), ("replay", _FORECAST), ("compare", _FORECAST)],
)
def test_each_help_paper_value_is_its_constant(command, options):
    shown = _paper_values(command)
    assert set(shown) == options
    for opt, text in shown.items():
        value = HOMES[opt]
        assert text == (f"{value:g}" if isinstance(value, float) else str(value)), opt
        assert value == PAPER_SECTION_4[opt], opt  # the home holds the paper's value


def test_the_paper_keys_are_the_forecast_options_that_name_the_paper():
    from o2o_select.cli.options import FORECAST_OPTIONS

    named = {o.flags[0] for o in FORECAST_OPTIONS.values() if o.key in PAPER_KEYS}
    assert named == _FORECAST


def test_no_cli_module_types_a_paper_value():
    cli = Path(o2o_select.cli.__file__).parent
    typed = [
        f"{f.name}: {m.group(0)}"
        for f in sorted(cli.glob("*.py"))
        for m in re.finditer(r"\(paper: [0-9a-z][^)]*\)", f.read_text())  # typed
    ]
    assert typed == []
