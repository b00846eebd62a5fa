"""Typed configuration of ``o2o experiment`` (the paper's Section 4 as one pipeline).

A config is a TOML file with one table per stage::

    [suite]    envs, kinds, seeds, extra seeds for some pairs
    [dataset]  how each env's datasets are made (one behaviour SAC per env and seed)
    [pool]     the candidate grid and its offline pretraining and OPE
    [bank]     the online sweep: J iterations, M evaluation episodes per checkpoint
               (:class:`~o2o_select.experiments.bankbuild.BankConfig`, ``o2o bank build``'s too)
    [replay]   budgets, replay seeds and strategies of Tables 1 and 2

Every table is a frozen dataclass; unknown keys and bad values are refused
with one line naming the key (``[bank] iterations: ...``).  A stage's output
is keyed by the hash of the config slice that determines it
(:func:`slice_key`), so a changed replay setting reruns only the replay and a
changed fine-tuning setting reruns banks, not pretraining.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from o2o_select.core.checks import check_seed, is_int
from o2o_select.core.configio import convert, from_table, load_toml, where
from o2o_select.core.errors import O2OError
from o2o_select.core.strategies import PAPER_ORDER
from o2o_select.experiments.bankbuild import BankConfig
from o2o_select.experiments.offline import PoolSettings
from o2o_select.rl.datasets.config import DatasetConfig
from o2o_select.rl.pool import PAPER_ALGOS

#: An experiment's ``name``: the folder ``runs/<name>`` it writes to by default, so
#: one plain folder name -- no ``/``, no ``..``, nothing absolute or hidden.
NAME_RE = re.compile(r"[^\W][\w.+ -]{0,99}")

#: Dataset kinds of the paper's tables, in their row order.
PAPER_KINDS = ("random", "medium-replay", "medium", "medium-expert")


def _int_list(table: str, key: str, v: Any, positive: bool = True) -> tuple[int, ...]:
    if not isinstance(v, list | tuple) or not v:
        raise O2OError(f"{where(table, key)}: must be a non-empty list of integers, got {v!r}")
    out = []
    for x in v:
        if not is_int(x, 1 if positive else 0):
            sign = "positive" if positive else "non-negative"
            raise O2OError(f"{where(table, key)}: entries must be {sign} integers, got {x!r}")
        if key == "seeds":
            check_seed(x, f"{where(table, key)}: entries")
        out.append(x)
    return tuple(out)


def _str_list(table: str, key: str, v: Any) -> tuple[str, ...]:
    return convert(tuple[str, ...], v, where(table, key))  # type: ignore[no-any-return]


@dataclass(frozen=True)
class ExtraSeeds:
    """More seeds for some pairs (``[[suite.extra]]``): ``pairs`` are ``ENV:KIND``."""

    pairs: tuple[str, ...]
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class SuiteConfig:
    """Which (env, dataset kind, seed) triples the experiment builds."""

    envs: tuple[str, ...]
    kinds: tuple[str, ...] = PAPER_KINDS
    seeds: tuple[int, ...] = (0,)
    extra: tuple[ExtraSeeds, ...] = ()

    def __post_init__(self) -> None:
        from o2o_select.rl.datasets import KINDS

        for k in self.kinds:
            if k not in KINDS:
                raise O2OError(f"[suite] kinds: unknown kind {k!r}; choose from {', '.join(KINDS)}")
        known = {f"{e}:{k}" for e in self.envs for k in self.kinds}
        for x in self.extra:
            for p in x.pairs:
                if p not in known:
                    raise O2OError(
                        f"[suite.extra] pairs: {p!r} is not an ENV:KIND of [suite] "
                        f"(e.g. {self.envs[0]}:{self.kinds[0]})"
                    )


@dataclass(frozen=True)
class PoolConfig(PoolSettings):
    """``[pool]``: the paper's 16-candidate grid and its offline stage.

    ``algos`` x {default, half} batch x {default, half} learning rates is the
    grid (the paper's four algorithms by default; the grid's "half" batch halves
    ``batch_size``).  Pretraining and OPE are the keys of
    :class:`~o2o_select.experiments.offline.PoolSettings`, the same keys and
    defaults as ``o2o run``'s ``[offline]`` table, declared there once.
    """

    algos: tuple[str, ...] = PAPER_ALGOS

    def __post_init__(self) -> None:
        super().__post_init__()
        for a in self.algos:
            if a not in PAPER_ALGOS:
                raise O2OError(
                    f"[pool] algos: unknown algorithm {a!r}; choose from {', '.join(PAPER_ALGOS)}"
                )


@dataclass(frozen=True)
class ReplayConfig:
    """Tables 1 and 2: budgets, replay seeds per bank, strategies; the OPE-sensitivity section.

    ``sensitivity`` lists target rank correlations ρ (e.g. ``[1.0, 0.6, 0.2, -0.2]``): the
    results page then replays every strategy with the pool ranked by the banks' true v_0
    degraded to each ρ (``sensitivity_draws`` seeded draws per level below 1) and by every
    estimate the banks carry (:mod:`o2o_select.experiments.sensitivity`).  ``None``: no section.

    ``ope_chosen_on`` names the pairs (``ENV:KIND:SEED``) the ranking estimate (``[pool]
    ope_key`` and its settings) was chosen on: the page reports each estimate's ρ with and
    without their banks, so the figure that judges the estimator is not measured on the data
    that chose it.
    """

    budgets: tuple[int, ...] = (160_000, 320_000)
    seeds: int = 4
    strategies: tuple[str, ...] = (*PAPER_ORDER, "ours-explore")
    sensitivity: tuple[float, ...] | None = None
    sensitivity_draws: int = 2
    ope_chosen_on: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        from o2o_select.core.strategies import STRATEGIES
        from o2o_select.experiments.sensitivity import level_fields

        level_fields(
            self.sensitivity or (),
            self.sensitivity_draws,
            ("[replay] sensitivity", "[replay] sensitivity_draws"),
        )

        for s in self.strategies:
            if s not in STRATEGIES:
                raise O2OError(
                    f"[replay] strategies: unknown strategy {s!r}; "
                    f"choose from {', '.join(sorted(STRATEGIES))}"
                )


@dataclass(frozen=True)
class ExperimentConfig:
    """A whole experiment; ``name`` labels its results page."""

    name: str
    suite: SuiteConfig
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    pool: PoolConfig = field(default_factory=PoolConfig)
    bank: BankConfig = field(default_factory=BankConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    #: ``[dataset.env."ENV"]``: dataset settings that differ for one env (an env
    #: whose behaviour SAC needs more steps); the time limit is shared by all.
    dataset_env: dict[str, DatasetConfig] = field(default_factory=dict)
    source: str = ""

    def __post_init__(self) -> None:
        triples = {f"{e}:{k}:{sd}" for e, k, sd in self.triples()}
        for sel in self.replay.ope_chosen_on or ():
            if sel not in triples:
                example = min(triples) if triples else "ENV:KIND:SEED"
                raise O2OError(
                    f"[replay] ope_chosen_on: {sel!r} is not a pair of this suite "
                    f"(ENV:KIND:SEED, e.g. {example!r})"
                )
        b = self.bank
        need = max(self.replay.budgets) // b.finetune_steps
        if need > b.iterations:
            raise O2OError(
                f"[replay] budgets: {max(self.replay.budgets)} needs "
                f"{need} fine-tuning iterations of {b.finetune_steps}, "
                f"[bank] iterations is {b.iterations}"
            )
        one = b.finetune_steps + b.nominal_eval_steps
        if min(self.replay.budgets) < one:
            raise O2OError(
                f"[replay] budgets: {min(self.replay.budgets)} cannot pay one iteration "
                f"of Algorithm 1 ({b.finetune_steps} + {b.nominal_eval_steps})"
            )

    def dataset_for(self, env: str) -> DatasetConfig:
        """The dataset settings of ``env``: ``[dataset]`` with its per-env overrides."""
        return self.dataset_env.get(env, self.dataset)

    def triples(self) -> list[tuple[str, str, int]]:
        """Every (env, kind, seed) built, in table order, extra seeds included."""
        out = [
            (e, k, s) for s in self.suite.seeds for e in self.suite.envs for k in self.suite.kinds
        ]
        for x in self.suite.extra:
            for p in x.pairs:
                e, k = p.rsplit(":", 1)
                out.extend((e, k, s) for s in x.seeds)
        return list(dict.fromkeys(out))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-ready dict (``source`` left out)."""
        d = asdict(self)
        d.pop("source", None)
        if not d["dataset_env"]:
            d.pop("dataset_env")
        return json.loads(json.dumps(d))


# -- loading ---------------------------------------------------------------------------
_TABLES: dict[str, type] = {
    "dataset": DatasetConfig,
    "pool": PoolConfig,
    "bank": BankConfig,
    "replay": ReplayConfig,
}


def _typed(table: str, cls: type, raw: Any) -> Any:
    """``cls(**raw)`` with every key checked (:func:`~o2o_select.core.configio.from_table`)."""
    return from_table(cls, raw, table, positive_ints=True)


def _suite(raw: Any) -> SuiteConfig:
    if not isinstance(raw, dict):
        raise O2OError("[suite]: missing; it lists envs (and kinds, seeds)")
    known = ("envs", "kinds", "seeds", "extra")
    for key in raw:
        if key not in known:
            raise O2OError(f"[suite] {key}: unknown key; known: {', '.join(known)}")
    if "envs" not in raw:
        raise O2OError("[suite] envs: missing (a list of gymnasium env ids)")
    extra = []
    for k, x in enumerate(raw.get("extra", [])):
        if (
            not isinstance(x, dict)
            or set(x) - {"pairs", "seeds"}
            or not {"pairs", "seeds"} <= set(x)
        ):
            raise O2OError(
                f"[[suite.extra]] entry {k}: needs exactly 'pairs' and 'seeds', got {x!r}"
            )
        extra.append(
            ExtraSeeds(
                _str_list("suite.extra", "pairs", x["pairs"]),
                _int_list("suite.extra", "seeds", x["seeds"], positive=False),
            )
        )
    return SuiteConfig(
        envs=_str_list("suite", "envs", raw["envs"]),
        kinds=_str_list("suite", "kinds", raw.get("kinds", list(PAPER_KINDS))),
        seeds=_int_list("suite", "seeds", raw.get("seeds", [0]), positive=False),
        extra=tuple(extra),
    )


def config_from_record(rec: dict[str, Any], source: str = "<record>") -> ExperimentConfig:
    """The config :meth:`ExperimentConfig.to_dict` recorded (a bank's provenance).

    ``to_dict`` writes per-env dataset settings as ``dataset_env`` (each a whole
    ``[dataset]``); they go back as the ``[dataset.env."ENV"]`` overrides they came from.
    """
    rec = dict(rec)
    replay = rec.get("replay")
    if isinstance(replay, dict) and replay.get("sensitivity") == []:
        # Records of 2506e8e wrote "no sensitivity section" as [] (a config file cannot).
        rec["replay"] = {k: v for k, v in replay.items() if k != "sensitivity"}
    per_env = rec.pop("dataset_env", None)
    if isinstance(per_env, dict) and per_env:
        base = dict(rec.get("dataset", {}))
        rec["dataset"] = dict(
            base,
            env={e: {k: v for k, v in d.items() if base.get(k) != v} for e, d in per_env.items()},
        )
    return config_from_dict(rec, source)


def config_from_dict(raw: dict[str, Any], source: str = "<config>") -> ExperimentConfig:
    """Validate a parsed TOML document into an :class:`ExperimentConfig`."""
    known = ("name", "suite", *_TABLES)
    for key in raw:
        if key not in known:
            raise O2OError(f"{source}: unknown table or key {key!r}; known: {', '.join(known)}")
    name = raw.get("name", Path(source).stem)
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise O2OError(
            f"{source}: name must be a folder name (letters, digits, '_', '-', '.', '+' and "
            f"spaces, at most 100, not starting with '.', '-' or a space), got {name!r}"
        )
    per_env = {}
    if isinstance(raw.get("dataset"), dict) and "env" in raw["dataset"]:
        raw = dict(raw, dataset=dict(raw["dataset"]))
        per_env = raw["dataset"].pop("env")
        if not isinstance(per_env, dict):
            raise O2OError('[dataset.env]: must be tables like [dataset.env."HopperBulletEnv-v0"]')
    kw = {t: _typed(t, cls, raw[t]) for t, cls in _TABLES.items() if t in raw}
    suite = _suite(raw.get("suite"))
    base = kw.get("dataset", DatasetConfig())
    dataset_env = {}
    for env, over in per_env.items():
        where = f'dataset.env."{env}"'
        if env not in suite.envs:
            raise O2OError(f"[{where}]: {env!r} is not one of [suite] envs")
        if not isinstance(over, dict):
            raise O2OError(f"[{where}]: must be a table")
        if "max_episode_steps" in over:
            raise O2OError(
                f"[{where}] max_episode_steps: the time limit is shared by every env; "
                "set it in [dataset]"
            )
        typed = _typed(where, DatasetConfig, over)
        dataset_env[env] = replace(base, **{k: getattr(typed, k) for k in over})
    return ExperimentConfig(name=name, suite=suite, source=source, dataset_env=dataset_env, **kw)


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate an experiment TOML file.

    Raises
    ------
    O2OError
        One line naming the file and the key at fault.
    """
    p = Path(path)
    raw = load_toml(p)
    try:
        return config_from_dict(raw, str(p))
    except O2OError as e:
        msg = str(e)
        raise O2OError(msg if msg.startswith(str(p)) else f"{p}: {msg}") from None


# -- stage keys --------------------------------------------------------------------------
def slice_key(*parts: Any) -> str:
    """sha256 of the canonical JSON of ``parts``: the identity of a stage's output."""
    blob = json.dumps(parts, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def settings(section: Any) -> dict[str, Any]:
    """The fields of a config table that differ from their defaults (what a key hashes).

    Leaving defaults out means a setting added later, whose default keeps the
    old behaviour, does not invalidate finished stages; changing a default's
    *value* must bump the stage's version tag in the key instead.
    """
    out = {}
    for f in fields(section):
        v = getattr(section, f.name)
        default = f.default_factory() if f.default_factory is not MISSING else f.default
        if f.default is MISSING and f.default_factory is MISSING or v != default:
            out[f.name] = v
    return json.loads(json.dumps(out))


#: ``[dataset]`` keys that only gate a dataset (refuse it or let it through unchanged), so they
#: are not part of its key: a folder's datasets made before a gate was set stay valid.
DATASET_GATES = ("medium_range",)


def dataset_key(cfg: ExperimentConfig, env: str, seed: int) -> str:
    """Key of the datasets of ``(env, seed)``: every kind comes from one SAC run."""
    recipe = {k: v for k, v in settings(cfg.dataset_for(env)).items() if k not in DATASET_GATES}
    return slice_key("dataset/1", env, int(seed), sorted(cfg.suite.kinds), recipe)


#: ``[pool]`` keys that configure the OPE stage, not the pretrained pool: changing them
#: re-estimates OPE (and re-assembles the banks) without touching pretraining or sweeps.
OPE_FIELDS = ("ope_steps", "fqe_hidden")


def _pool_settings(cfg: ExperimentConfig, ope: bool) -> dict[str, Any]:
    """``[pool]``'s non-default settings: the OPE stage's (``ope``) or the pool's own."""
    own = settings(cfg.pool).items()
    return {k: v for k, v in own if (k in OPE_FIELDS) == ope and k != "ope_key"}


def pool_key(cfg: ExperimentConfig, env: str, kind: str, seed: int) -> str:
    """Key of a pair's pretrained pool: the dataset's key plus ``[pool]`` without its OPE keys."""
    return slice_key("pool/2", dataset_key(cfg, env, seed), kind, _pool_settings(cfg, False))


def ope_stage_key(cfg: ExperimentConfig, env: str, kind: str, seed: int) -> str:
    """Key of a pair's OPE estimates: the pool's key plus the OPE settings (:data:`OPE_FIELDS`)."""
    return slice_key("ope/2", pool_key(cfg, env, kind, seed), _pool_settings(cfg, True))


def sweep_key(cfg: ExperimentConfig, env: str, kind: str, seed: int) -> str:
    """Key of a pair's fine-tuning sweep (the bank's curves): the pool's key plus ``[bank]``."""
    return slice_key("sweep/2", pool_key(cfg, env, kind, seed), settings(cfg.bank))


def bank_key(cfg: ExperimentConfig, env: str, kind: str, seed: int) -> str:
    """Key of a pair's curve bank: its sweep, its OPE estimates and the one that ranks."""
    return slice_key(
        "bank/2",
        sweep_key(cfg, env, kind, seed),
        ope_stage_key(cfg, env, kind, seed),
        cfg.pool.ope_key,
    )


def legacy_bank_key(cfg: ExperimentConfig, env: str, kind: str, seed: int) -> str:
    """The ``bank/1`` key of banks built before OPE was its own stage (v1 of the suite).

    Then one key covered the pool *and* its OPE, so a better OPE rebuilt everything.
    Used only to check a v1 bank's provenance against the config it records.
    """
    pool = settings(cfg.pool)
    for k, v1_default in _V1_POOL_DEFAULTS.items():  # hashed against v1's defaults
        if getattr(cfg.pool, k) == v1_default:
            pool.pop(k, None)
        else:
            pool[k] = getattr(cfg.pool, k)
    off = slice_key("offline/1", dataset_key(cfg, env, seed), kind, pool)
    return slice_key("bank/1", off, settings(cfg.bank))


#: ``[pool]`` defaults of v1 that changed since (``ope_key``: ``fqe`` -> ``fqe-bounded``,
#: chosen by benchmarks/ope_study.py); :func:`legacy_bank_key` hashes against these.
_V1_POOL_DEFAULTS: dict[str, Any] = {"ope_key": "fqe"}


def curves_key(bank_doc: dict[str, Any], env: str, kind: str, seed: int) -> str | None:
    """The sweep key of a bank's curves (:func:`sweep_key`), from its provenance.

    A bank of this version records it (``stage_keys.sweep``); a v1 bank is checked
    against the config it records (its ``bank`` key must be that config's
    :func:`legacy_bank_key`) and its sweep key is recomputed from that config.
    ``None`` when the provenance does not prove either.
    """
    prov = bank_doc.get("provenance")
    if not isinstance(prov, dict):
        return None
    keys = prov.get("stage_keys")
    if not isinstance(keys, dict):
        return None
    if isinstance(keys.get("sweep"), str):
        return str(keys["sweep"])
    try:
        bcfg = config_from_record(prov["config"], "the bank's provenance")
    except (O2OError, KeyError, TypeError, ValueError, AttributeError):
        return None
    if keys.get("bank") != legacy_bank_key(bcfg, env, kind, seed):
        return None
    return sweep_key(bcfg, env, kind, seed)
