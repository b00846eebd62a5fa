"""``o2o config show``: the effective run config, as a TOML file ``o2o run --config`` reads."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.core.errors import O2OError

config_app = typer.Typer(help="Run configs: print them as TOML.", no_args_is_help=True)
app.add_typer(config_app, name="config")

#: The keys a template leaves for the user to fill in, and what they take.
_REQUIRED_NOTES = {
    "offline.env": "required: a gymnasium env id, e.g. HopperBulletEnv-v0",
    "offline.dataset": "required: a dataset file, or random, medium, medium-replay, "
    "medium-expert, expert",
    "online.budget": "required: the online interaction budget N (transitions)",
}


@config_app.command("show")
def show_cmd(
    source: Annotated[
        Path | None,
        typer.Argument(
            help="A run folder (its config.json) or a run config TOML file; "
            "default: the defaults, as a template."
        ),
    ] = None,
    strategy: Annotated[
        str | None,
        typer.Option(
            "--strategy",
            help="A template that runs this strategy, with its settings table "
            "(\\[strategy.NAME]: its defaults unless SOURCE sets them).",
        ),
    ] = None,
) -> None:
    """Print the effective run config as TOML (every key, defaults written out)."""
    print(show_text(source, strategy), end="")


def show_text(source: Path | None, strategy: str | None = None) -> str:
    """What ``o2o config show`` prints (see :func:`show_cmd`)."""
    from o2o_select.core.configio import table_of, to_toml
    from o2o_select.core.strategies import STRATEGIES, default_settings
    from o2o_select.experiments.runconfig import (
        FORMAT,
        UNSET_NOTES,
        default_tables,
        no_settings_reason,
    )

    if strategy is not None and strategy.lower() not in STRATEGIES:
        raise O2OError(f"--strategy {strategy!r}: choose from {', '.join(STRATEGIES)}")
    name = strategy.lower() if strategy is not None else None
    if source is None:
        tables: dict[str, Any] = default_tables()
        if name is not None:
            tables["online"]["strategies"] = [name]
        have: dict[str, Any] = {}
        head = "# o2o run config: fill in the required keys, then: o2o run --config FILE\n"
    else:
        cfg = _load(source)
        d = cfg.to_dict()
        tables = {"offline": d["offline"], "online": d["online"]}
        have = d.get("strategy", {})
        head = f"# effective run config of {source}\n"
    if name is not None:
        if name in have:
            have = {name: have[name]}
        else:
            settings = default_settings(name)
            if settings is None:
                head += f"# strategy {name} {no_settings_reason(name)}\n"
                have = {}
            else:
                have = {name: table_of(settings)}
    elif source is None:
        have = {}
    if have:
        tables["strategy"] = have
    body = to_toml(tables, notes={**UNSET_NOTES, **_REQUIRED_NOTES})
    return f'{head}format = "{FORMAT}"\n\n{body}'


def _load(source: Path) -> Any:
    """The run config in a run folder or a TOML file."""
    from o2o_select.experiments.live_run import load_run_config
    from o2o_select.experiments.runconfig import load_run_toml

    if source.is_dir():
        return load_run_config(source)
    if not source.exists():
        raise O2OError(f"{source}: no such run folder or config file")
    return load_run_toml(source)
