"""The configuration of ``o2o run``: typed tables, loadable from TOML, the one home of defaults.

A run config has these tables::

    [offline]          OfflineConfig: env, dataset, the candidate pool, pretraining, OPE
    [online]           OnlineConfig: budget, strategies, costs
    [online.forecast]  ForecastSettings: Algorithm 1's forecast constants
    [strategy.NAME]    settings of a listed strategy that has its own config class
                       (cover, etc, halving, rucbe, aops, ours-repaired)

The same layout is ``config.json`` in a run folder, the file ``o2o run --config``
reads and what ``o2o config show`` prints.  Command-line options override a
table's keys (:func:`merge`); ``--resume`` refuses any that differ from the
stored run (:func:`differences`).

Format ``o2o-run/2`` nests the forecast keys in ``[online.forecast]``;
``o2o-run/1`` had them flat in ``[online]``, and is refused in one line saying
what to move (:data:`OLD_FORMATS`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from o2o_select.core.arena import PAPER_EVAL_STEPS, PAPER_FINETUNE_STEPS
from o2o_select.core.configio import (
    ConfigError,
    defaults_of,
    from_table,
    load_toml,
    merge,
    table_of,
    to_toml,
)
from o2o_select.core.errors import BudgetError, O2OError
from o2o_select.core.forecast_settings import ForecastSettings
from o2o_select.core.strategies import STRATEGIES
from o2o_select.experiments.offline import OfflineConfig

FORMAT = "o2o-run/2"
#: The forecast keys, ``[online.forecast]``'s since ``o2o-run/2`` (``[online]``'s before).
FORECAST_KEYS: tuple[str, ...] = tuple(f.name for f in fields(ForecastSettings))
#: Formats this version no longer reads, and what changed since each.
OLD_FORMATS = {
    "o2o-run/1": f"its forecast keys ({', '.join(FORECAST_KEYS)}) moved from [online] "
    "to [online.forecast]",
}
#: What "unset" means for the optional keys (``o2o config show`` writes them as comments).
UNSET_NOTES = {
    "offline.pool": "unset: the paper's 16-candidate grid",
    "offline.hidden_units": "unset: d3rlpy's default networks",
    "offline.batch_size": "unset: d3rlpy's default batch sizes",
}


@dataclass(frozen=True)
class OnlineConfig:
    """The online stage: budget, costs and Algorithm 1's constants (paper defaults).

    ``forecast`` is Algorithm 1's forecast constants, the nested table
    ``[online.forecast]`` (a
    :class:`~o2o_select.core.forecast_settings.ForecastSettings`, whose defaults
    are the only ones).  ``settings`` maps a listed strategy to its own config
    (``[strategy.cover]``: a :class:`~o2o_select.core.strategies.CoverConfig`,
    ...); a strategy left out runs with its defaults.
    """

    budget: int
    strategies: tuple[str, ...] = ("recommended",)
    finetune_steps: int = PAPER_FINETUNE_STEPS
    eval_steps: int = PAPER_EVAL_STEPS
    forecast: ForecastSettings = field(default_factory=ForecastSettings)
    settings: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for s in self.strategies:
            if s not in STRATEGIES:
                raise ConfigError(f"unknown strategy {s!r}; choose from {', '.join(STRATEGIES)}")
            if STRATEGIES[s].needs_oracle:
                raise ConfigError(f"strategy {s!r} needs true values, which only a curve bank has")
        if not self.strategies:
            raise ConfigError("give at least one strategy")
        for name in ("budget", "finetune_steps", "eval_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise BudgetError(f"{name} must be a positive integer, got {v!r}")
        if not isinstance(self.forecast, ForecastSettings):
            raise ConfigError(f"forecast must be a ForecastSettings, got {self.forecast!r}")
        try:  # the model's name and every forecast constant, checked now
            self.ours_config()
        except O2OError as e:
            raise type(e)(f"[online.forecast] {e}") from None
        typed = {name: self._typed_settings(name, v) for name, v in self.settings.items()}
        object.__setattr__(self, "settings", typed)

    def _typed_settings(self, name: str, value: Any) -> Any:
        at = f"[strategy.{name}]"
        if name not in self.strategies:
            raise ConfigError(f"{at}: {name!r} is not one of the run's strategies")
        cls = STRATEGIES[name].config_class
        if cls is None:
            raise ConfigError(f"{at}: strategy {name!r} {no_settings_reason(name)}")
        if isinstance(value, cls):
            return value
        return from_table(cls, value, f"strategy.{name}")

    def ours_config(self) -> Any:
        """Algorithm 1's :class:`~o2o_select.core.strategies.OursConfig` of this run."""
        return self.forecast.ours_config()

    def strategy_config(self, name: str) -> Any | None:
        """The config strategy ``name`` is built with (``None``: its defaults)."""
        if STRATEGIES[name].takes_forecast_config:
            return self.ours_config()
        return self.settings.get(name)

    def check_budget(self, n_candidates: int) -> None:
        """A budget below any chosen strategy's declared minimum is refused, naming the strategy."""
        for s in self.strategies:
            msg = STRATEGIES[s].budget_shortfall(
                self.budget, self.finetune_steps, self.eval_steps, n_candidates, label=s
            )
            if msg is not None:
                raise BudgetError(msg)


def no_settings_reason(name: str) -> str:
    """Why strategy ``name`` (one without a ``config_class``) has no ``[strategy.NAME]`` table."""
    if STRATEGIES[name].takes_forecast_config:
        return "has no settings of its own; its settings are [online.forecast]'s"
    return "has no settings of its own"


#: The tables of a run config and their classes (``strategy`` is handled apart).
TABLES: dict[str, type] = {"offline": OfflineConfig, "online": OnlineConfig}


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run; written to ``config.json``."""

    offline: OfflineConfig
    online: OnlineConfig
    format: str = FORMAT

    def to_dict(self) -> dict[str, Any]:
        """``config.json``'s content: ``format``, ``offline``, ``online`` (, ``strategy``).

        ``strategy`` is left out when no strategy has settings, so the JSON (and
        the hash journals keep of it) of a run without any stays what it was.
        """
        d = asdict(self)
        d["online"].pop("settings")
        if self.online.settings:
            # table_of: only config-file keys (a code-only field such as ours-repaired's
            # Forecaster is not written, so the file reads back).
            d["strategy"] = {k: table_of(v) for k, v in self.online.settings.items()}
        return d

    def to_toml(self) -> str:
        """The config as a TOML file that :func:`load_run_toml` reads back unchanged."""
        d = self.to_dict()
        tables = {k: d[k] for k in ("offline", "online")}
        if "strategy" in d:
            tables["strategy"] = d["strategy"]
        head = f'format = "{self.format}"\n\n'
        return head + to_toml(tables, notes=UNSET_NOTES)

    @staticmethod
    def from_dict(d: Any, where: str = "config", *, run_folder: bool = False) -> RunConfig:
        """Validate a parsed ``config.json`` or TOML document.

        Parameters
        ----------
        d
            The parsed document.
        where
            The file's name in messages.
        run_folder
            ``d`` is a run folder's ``config.json`` (an old format's refusal then
            says to start the run again: its journals hash the old layout).

        Raises
        ------
        ConfigError
            One line naming ``where`` and the table and key at fault; for a
            format of :data:`OLD_FORMATS`, what changed and what to do.
        """
        if not isinstance(d, dict) or not isinstance(d.get("offline"), dict):
            raise ConfigError(f"{where}: not an o2o run configuration (no [offline] table)")
        if not isinstance(d.get("online"), dict):
            raise ConfigError(f"{where}: not an o2o run configuration (no [online] table)")
        unknown = set(d) - {"format", "offline", "online", "strategy"}
        if unknown:
            raise ConfigError(
                f"{where}: unknown table or key {sorted(unknown)[0]!r}; "
                "known: format, offline, online, strategy"
            )
        refuse_old_layout(d, where, run_folder)
        fmt = d.get("format", FORMAT)
        if fmt != FORMAT:
            raise ConfigError(f"{where}: format {fmt!r} is not {FORMAT!r}")
        strategy = d.get("strategy", {})
        if not isinstance(strategy, dict):
            raise ConfigError(f"{where}: [strategy] must hold tables like [strategy.cover]")
        try:
            off = from_table(OfflineConfig, d["offline"], "offline")
            settings = {"settings": strategy}
            on = from_table(OnlineConfig, d["online"], "online", skip=("settings",), extra=settings)
        except O2OError as e:
            raise type(e)(f"{where}: {e}") from None
        return RunConfig(off, on, fmt)


def refuse_old_layout(d: dict[str, Any], where: str, run_folder: bool = False) -> None:
    """Refuse a config of a format of :data:`OLD_FORMATS`, or one with a flat forecast key.

    Parameters
    ----------
    d
        The parsed document (or the tables a ``--config`` file gives ``--resume``).
    where
        The file's name in the message.
    run_folder
        ``d`` is a run folder's ``config.json``.

    Raises
    ------
    ConfigError
        One line naming ``where``, the old and the new format and what to do.
    """
    fmt = d.get("format", FORMAT)
    if isinstance(fmt, str) and fmt in OLD_FORMATS:
        head = f"{where}: format {fmt!r} is an older o2o-select's, this one reads {FORMAT!r}"
        if run_folder:  # config.json is hashed into the journals: an edited one is refused
            raise ConfigError(
                f"{head} ({OLD_FORMATS[fmt]}); start the run again, or finish it with the "
                "o2o-select that began it"
            )
        raise ConfigError(
            f'{head}: {OLD_FORMATS[fmt]}; move them there and set format = "{FORMAT}"'
        )
    online = d.get("online")
    flat = [k for k in online if k in FORECAST_KEYS] if isinstance(online, dict) else []
    if flat:
        raise ConfigError(
            f"{where}: [online] {flat[0]}: a forecast key, [online.forecast]'s since "
            f"format {FORMAT!r}; move it there"
        )


def load_run_toml(
    path: str | Path, overrides: dict[str, dict[str, Any]] | None = None
) -> RunConfig:
    """A run config from a TOML file, with ``overrides`` (``{"online": {"budget": 8000}}``).

    Raises
    ------
    ConfigError
        One line naming the file and the key at fault.
    """
    raw = load_toml(path)
    return RunConfig.from_dict(merge(raw, overrides or {}), str(path))


def differences(stored: RunConfig, given: dict[str, Any]) -> list[str]:
    """``table.key: stored X, given Y`` for each given key whose value differs from the run's.

    ``given`` holds the tables a command line or file sets, nested as in TOML
    (``{"online": {...}, "strategy": {"cover": {...}}}``); keys it leaves out
    are not compared, and scalars beside the tables (``format``) are skipped.
    """
    return _differences(stored.to_dict(), given, "")


def _differences(have: Any, given: dict[str, Any], prefix: str) -> list[str]:
    out = []
    for key, v in given.items():
        old = have.get(key) if isinstance(have, dict) else None
        if isinstance(v, dict):
            out.extend(_differences(old if isinstance(old, dict) else {}, v, f"{prefix}{key}."))
        elif prefix:
            norm = list(v) if isinstance(v, tuple) else v
            old = list(old) if isinstance(old, tuple) else old
            if norm != old:
                out.append(f"{prefix}{key}: stored {old!r}, given {norm!r}")
    return out


def default_tables() -> dict[str, dict[str, Any]]:
    """Each table's settable keys and defaults (required keys as ``None``)."""
    return {name: defaults_of(cls, skip=("settings",)) for name, cls in TABLES.items()}
