"""Options shared by several ``o2o`` commands (Algorithm 1's forecast settings).

The forecast options are declared once, in :data:`FORECAST_OPTIONS`: ``o2o
replay`` and ``o2o compare`` give them :class:`ForecastSettings`' defaults,
``o2o run`` gives them none (an option left out keeps the config's
``[online.forecast]`` value).  Every help string's ``(paper: ...)`` is read
from the constant it names (:func:`with_paper`), never typed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.core.errors import O2OError
from o2o_select.core.forecast_settings import PAPER_KEYS, ForecastSettings

#: The paper's forecast settings: every command's defaults for the options below.
FORECAST = ForecastSettings()


def with_paper(text: str, value: Any) -> str:
    """``text`` with ``(paper: V)`` before its closing full stop (``V`` of 95.0: ``95``)."""
    shown = f"{value:g}" if isinstance(value, float) else str(value)
    body = text.removesuffix(".")
    return f"{body} (paper: {shown})" + ("." if body != text else "")


@dataclass(frozen=True)
class ForecastOption:
    """One forecast option: its flags, the :class:`ForecastSettings` field it sets, its help."""

    flags: tuple[str, ...]
    key: str
    text: str

    def help(self) -> str:
        """The help text, with the paper's value where the default is the paper's."""
        if self.key in PAPER_KEYS:
            return with_paper(self.text, getattr(FORECAST, self.key))
        return self.text


#: The forecast options: parameter name -> option (one declaration for every command).
FORECAST_OPTIONS: dict[str, ForecastOption] = {
    "model": ForecastOption(
        ("--model",), "model", "Forecast model: ar<p>-const, ar<p>-arch<q>, ar<p>-garch<p><q>."
    ),
    "simulations": ForecastOption(
        ("--simulations",), "simulations", "R, simulated paths per forecast."
    ),
    "quantile": ForecastOption(("--quantile",), "quantile", "UCB percentile."),
    "pseudo": ForecastOption(
        ("--pseudo-obs",), "pseudo_observations", "Pseudo-observations of v_B."
    ),
    "max_root": ForecastOption(
        ("--max-root",),
        "max_root",
        "AR spectral radius above which the fallback bound is used (inf: never).",
    ),
    "unfittable": ForecastOption(
        ("--unfittable",),
        "unfittable",
        "UCB while a series is too short for the model: last, random-walk, ladder "
        "or legacy (the paper leaves it open).",
    ),
    "standardize": ForecastOption(
        ("--standardize/--raw-series",),
        "standardize",
        "Fit the standardised value series or the raw one.",
    ),
}
#: The table the forecast options set in a run config.
FORECAST_TABLE = "online.forecast"
#: The forecast options as run-config keys: parameter -> (table, key).
FORECAST_CONFIG_KEYS: dict[str, tuple[str, str]] = {
    p: (FORECAST_TABLE, o.key) for p, o in FORECAST_OPTIONS.items()
}


def forecast_option(param: str, config: ConfigOptions | None = None) -> Any:
    """The ``typer.Option`` of forecast parameter ``param``.

    With ``config`` (``o2o run``), its help names the config's default too.
    """
    o = FORECAST_OPTIONS[param]
    text = o.help() if config is None else config.help(param, o.help())
    return typer.Option(*o.flags, help=text)


ModelOpt = Annotated[str, forecast_option("model")]
SimulationsOpt = Annotated[int, forecast_option("simulations")]
QuantileOpt = Annotated[float, forecast_option("quantile")]
PseudoOpt = Annotated[int, forecast_option("pseudo")]
MaxRootOpt = Annotated[float, forecast_option("max_root")]
UnfittableOpt = Annotated[str, forecast_option("unfittable")]
StandardizeOpt = Annotated[bool, forecast_option("standardize")]
WorkersOpt = Annotated[
    int | None, typer.Option("--workers", help="Processes (default: all cores).")
]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines on stderr.")]
OpeFieldOpt = Annotated[
    str,
    typer.Option(
        "--ope-field",
        help="What ranks the pool: ope, another candidate field (fqe, critic), "
        "estimates.NAME, v0 (true values) or v0@RHO#DRAW (v0 degraded to rank correlation RHO).",
    ),
]


def forecast_settings(
    model: str,
    simulations: int,
    quantile: float,
    pseudo: int,
    max_root: float,
    unfittable: str = FORECAST.unfittable,
    standardize: bool = FORECAST.standardize,
) -> Any:
    """The ``OursConfig`` of the forecast options (refused in one line when out of range)."""
    try:
        return ForecastSettings(
            pseudo_observations=pseudo,
            model=model,
            simulations=simulations,
            quantile=quantile,
            max_root=max_root,
            unfittable=unfittable,
            standardize=standardize,
        ).ours_config()
    except O2OError as e:
        if str(e).startswith("unfittable "):
            raise O2OError(f"--{e}") from None
        raise


def check_out_file(path: Path, opt: str = "--out") -> Path:
    """Refuse an output *file* whose folder does not exist (it is never made silently).

    As ``o2o dataset make`` and ``o2o bank build --output`` do; output *folders*
    (``o2o run --out``, ``o2o compare --out``) are made with their parents.

    Raises
    ------
    O2OError
        ``"<opt> <path>: folder <parent> does not exist"`` (or ``is a folder``).
    """
    if path.is_dir():
        raise O2OError(f"{opt} {path}: is a folder; give a file name")
    if not path.parent.is_dir():
        raise O2OError(f"{opt} {path}: folder {path.parent} does not exist")
    return path


def parse_sizes(text: str, what: str = "--hidden") -> tuple[int, ...]:
    """Comma-separated positive integers (network sizes such as ``64,64``) as a tuple.

    Parameters
    ----------
    text
        The option's value; empty items are skipped.
    what
        The option's name in the message.

    Raises
    ------
    O2OError
        If an item is not an integer, none is given, or one is below 1.
    """
    try:
        sizes = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        sizes = ()
    if not sizes or any(s < 1 for s in sizes):
        raise O2OError(
            f"{what}: expected comma-separated positive integers like 64,64, got {text!r}"
        )
    return sizes


#: Options that set the ``[offline]`` table (``OfflineConfig``), shared by ``o2o run`` and
#: ``o2o bank build``: parameter -> (table, key).
OFFLINE_OPTIONS: dict[str, tuple[str, str]] = {
    "env": ("offline", "env"),
    "dataset": ("offline", "dataset"),
    "seed": ("offline", "seed"),
    "pool": ("offline", "pool"),
    "dataset_size": ("offline", "dataset_size"),
    "sac_steps": ("offline", "sac_steps"),
    "sac_hidden": ("offline", "sac_hidden"),
    "hidden": ("offline", "hidden_units"),
    "batch_size": ("offline", "batch_size"),
    "pretrain_steps": ("offline", "pretrain_steps"),
    "ope_steps": ("offline", "ope_steps"),
    "fqe_hidden": ("offline", "fqe_hidden"),
    "ope_key": ("offline", "ope_key"),
}
#: How the ``[offline]`` options given as text become config values.
OFFLINE_PARSERS: dict[str, Callable[[Any], Any]] = {
    "sac_hidden": lambda v: parse_sizes(v, "--sac-hidden"),
    "hidden": lambda v: parse_sizes(v, "--hidden"),
    "fqe_hidden": lambda v: parse_sizes(v, "--fqe-hidden"),
}


def given(value: Any) -> bool:
    """Whether an option was given (typer passes an absent list option as ``()``)."""
    return value is not None and value != () and value != []


@dataclass(frozen=True)
class ConfigOptions:
    """A command's options that set config keys, without defaults of their own.

    Each option defaults to "not given"; the dataclass behind its table holds
    the default, which the help shows.  Given options override a ``--config``
    file's keys, which override the defaults.

    Parameters
    ----------
    keys
        Parameter name -> ``(table, key)``; a dotted table (``online.forecast``)
        is a nested one.
    defaults
        Table -> key -> default (``None``: unset or required).
    notes
        ``table.key`` -> what an unset key means (``"unset: ..."``).
    parsers
        Parameter name -> function turning the option's text into the value.
    required
        Parameters that must be given when there is no ``--config`` file.
    instead
        What may stand in for them, in the refusal (``"--config FILE"``).
    """

    keys: dict[str, tuple[str, str]]
    defaults: dict[str, dict[str, Any]]
    notes: dict[str, str] = field(default_factory=dict)
    parsers: dict[str, Callable[[Any], Any]] = field(default_factory=dict)
    required: tuple[str, ...] = ()
    instead: str = "--config FILE"

    def help(self, param: str, text: str) -> str:
        """``text`` with the option's default, read from the config dataclass."""
        table, key = self.keys[param]
        v = _table_at(self.defaults, table)[key]
        if v is None:
            note = self.notes.get(f"{table}.{key}")
            if note is None:
                return f"{text} (required, here or in --config)"
            shown = note.removeprefix("unset: ")
        else:
            shown = ",".join(map(str, v)) if isinstance(v, list) else str(v)
        return f"{text} (default: {shown})"  # not [...]: rich would read it as markup

    def overrides(self, params: dict[str, Any]) -> dict[str, dict[str, Any]]:
        """The keys the command line sets: ``{"online": {"budget": 8000}, ...}``.

        A dotted table (``online.forecast``) is a nested one:
        ``{"online": {"forecast": {"quantile": 90.0}}}``.
        """
        out: dict[str, dict[str, Any]] = {t.split(".")[0]: {} for t, _ in self.keys.values()}
        for param, (table, key) in self.keys.items():
            v = params.get(param)
            if given(v):
                head, *rest = table.split(".")
                dest = out[head]
                for part in rest:
                    dest = dest.setdefault(part, {})
                dest[key] = self.parsers[param](v) if param in self.parsers else v
        return out

    def tables(
        self, ctx: typer.Context, config: Path | None, require: bool = True
    ) -> tuple[dict[str, Any], str]:
        """The ``--config`` file's tables (if any) with the given options over them, and
        where they came from (the file, or ``"options"``).

        Raises
        ------
        O2OError
            With ``require`` and no file: a required option is missing (one line naming it).
        """
        from o2o_select.core.configio import load_toml, merge

        given_keys = self.overrides(ctx.params)
        if config is None:
            missing = [flag(ctx, p) for p in self.required if not given(ctx.params.get(p))]
            if require and missing:
                raise O2OError(f"missing {', '.join(missing)} (or give {self.instead})")
            return given_keys, "options"
        return merge(load_toml(config), given_keys), str(config)

    def build(self, ctx: typer.Context, config: Path | None, make: Callable[..., Any]) -> Any:
        """``make(tables, where)`` of :meth:`tables`; a refusal of a key an option set names
        the option (:meth:`name_option`)."""
        raw, where = self.tables(ctx, config)
        try:
            return make(raw, where)
        except O2OError as e:
            raise self.name_option(ctx, e) from None

    def name_option(self, ctx: typer.Context, error: O2OError) -> O2OError:
        """``error`` about ``[table] key`` reworded to name the option that set the key."""
        msg = str(error)
        for param, (table, key) in self.keys.items():
            at = f"[{table}] {key}"
            if given(ctx.params.get(param)) and at in msg:
                tail = msg.split(at, 1)[1].lstrip(":")
                return type(error)(f"{flag(ctx, param)}:{tail}")
        return error


def _table_at(tables: dict[str, Any], table: str) -> dict[str, Any]:
    """Table ``table`` of ``tables``; a dotted name (``online.forecast``) is a nested one."""
    out = tables
    for part in table.split("."):
        out = out[part]
    return out


def flag(ctx: typer.Context, param: str) -> str:
    """The long option of parameter ``param`` (``pseudo`` -> ``--pseudo-obs``)."""
    opt = next(p for p in ctx.command.params if p.name == param)
    return max(opt.opts, key=len)
