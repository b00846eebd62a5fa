"""Curve banks (format ``o2o-curve-bank/1``): read, check, write and replay.

A curve bank records every candidate's evaluation episodes at every
fine-tuning checkpoint for one (environment, dataset, seed); the contract is
``curve-bank.md``.  :class:`BankArena` replays a bank exactly, so every
selection strategy can be scored cheaply against the known oracle.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from o2o_select.core.arena import Arena, CandidateInfo
from o2o_select.core.errors import BankError, BudgetError
from o2o_select.core.fsutil import atomic_write_bytes
from o2o_select.core.ledger import BudgetLedger

FORMAT = "o2o-curve-bank/1"

# Fields this module understands; everything else is carried in ``extra``.
_BANK_KEYS = (
    "format",
    "env",
    "dataset",
    "seed",
    "finetune_steps",
    "eval_steps",
    "behavior_value",
    "random_value",
    "candidates",
)
_CANDIDATE_KEYS = ("name", "algo", "hparams", "ope", "checkpoints")
_EPISODE_KEYS = ("returns", "lengths")


# -- data ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Episodes:
    """Episodes of one policy: ``returns[k]`` and ``lengths[k]`` describe episode ``k``.

    ``extra`` keeps unknown fields of a ``train`` block for round trips.
    """

    returns: np.ndarray
    lengths: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "returns", np.asarray(self.returns, dtype=np.float64))
        lengths = np.asarray(self.lengths)
        if lengths.size and lengths.dtype.kind not in "iu":
            raise BankError(f"episode lengths must be integers, got dtype {lengths.dtype}")
        object.__setattr__(self, "lengths", lengths.astype(np.int64))

    def __len__(self) -> int:
        return int(self.returns.shape[0])

    @property
    def mean(self) -> float:
        """Mean return (``nan`` when there are no episodes)."""
        return float(self.returns.mean()) if len(self) else math.nan


@dataclass(frozen=True, eq=False)
class BankCheckpoint:
    """Policy ``pi^i_j``: its evaluation episodes and, for ``j >= 1``, its training episodes."""

    eval: Episodes
    train: Episodes | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def value(self) -> float:
        """True value ``v^i_j``: the mean of the evaluation returns."""
        return self.eval.mean


@dataclass(eq=False)
class BankCandidate:
    """One pretrained candidate and its checkpoints ``j = 0, 1, ...``."""

    name: str
    algo: str
    hparams: dict[str, Any]
    ope: float
    checkpoints: list[BankCheckpoint]
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(eq=False)
class CurveBank:
    """A whole curve bank; ``path`` is where it was read from (for messages)."""

    env: str
    dataset: str
    seed: int | None
    finetune_steps: int
    eval_steps: int
    behavior_value: float
    random_value: float
    candidates: list[BankCandidate]
    extra: dict[str, Any] = field(default_factory=dict)
    path: str | None = None

    @property
    def where(self) -> str:
        """How messages name this bank."""
        return self.path or "<curve bank>"

    @property
    def n_candidates(self) -> int:
        """``K``."""
        return len(self.candidates)

    @property
    def n_checkpoints(self) -> int:
        """``J``: checkpoints per candidate (the same for all)."""
        return len(self.candidates[0].checkpoints) if self.candidates else 0

    def values(self) -> np.ndarray:
        """True values as a ``K x J`` array."""
        return np.array([[p.value for p in c.checkpoints] for c in self.candidates])

    def true_value(self, i: int, j: int) -> float:
        """True value ``v^i_j``."""
        return self.candidates[i].checkpoints[j].value

    def max_iterations(self, budget: int) -> int:
        """Most fine-tuning iterations a budget of ``budget`` transitions allows."""
        return int(budget) // self.finetune_steps

    def check_budget(self, budget: int) -> None:
        """Reject the bank for ``budget`` if it lacks checkpoints.

        Raises
        ------
        BankError
            If the bank has fewer than ``floor(budget / finetune_steps) + 1`` checkpoints.
        BudgetError
            If ``budget`` is not a non-negative integer.
        """
        if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 0:
            raise BudgetError(f"budget must be a non-negative integer, got {budget!r}")
        need = self.max_iterations(budget) + 1
        if self.n_checkpoints < need:
            raise BankError(
                f"{self.where}: budget {budget} needs {need} checkpoints, "
                f"the bank has {self.n_checkpoints}"
            )

    def oracle(self, budget: int) -> tuple[int, int, float]:
        """``(i*, j*, v*)``: the best policy reachable within ``budget`` (first on ties)."""
        self.check_budget(budget)
        v = self.values()[:, : self.max_iterations(budget) + 1]
        i, j = np.unravel_index(int(np.argmax(v)), v.shape)
        return int(i), int(j), float(v[i, j])

    def oracle_value(self, budget: int) -> float:
        """``v* = max over i and 0 <= j <= floor(budget / finetune_steps)`` of ``v^i_j``."""
        return self.oracle(budget)[2]

    def normalised_score(self, value: float, budget: int) -> float:
        """Score of a selected policy with true value ``value``, as in the paper's tables."""
        oracle = self.oracle_value(budget)
        if not oracle > self.random_value:
            raise BankError(
                f"{self.where}: the normaliser is degenerate for budget {budget}: the oracle "
                f"value {oracle:g} is not above the random value {self.random_value:g}"
            )
        return normalised_score(value, self.random_value, oracle)


def normalised_score(value: float, random_value: float, oracle_value: float) -> float:
    """``100 * (value - random_value) / (oracle_value - random_value)``.

    Raises
    ------
    BankError
        If ``oracle_value`` is not above ``random_value`` (the scale would be
        undefined or inverted).
    """
    if not oracle_value > random_value:
        raise BankError(
            f"the normaliser is degenerate: the oracle value {oracle_value:g} is not above "
            f"the random value {random_value:g}"
        )
    return 100.0 * (value - random_value) / (oracle_value - random_value)


# -- validation ---------------------------------------------------------------
#: Largest count (steps, lengths) a bank may state: far beyond any real run, and
#: small enough that sums over a bank stay exact in int64 and float64.
MAX_COUNT = 10**12


def _is_number(x: Any) -> bool:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int beyond float range (e.g. 10**400)
        return False


def _is_pos_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and 0 < x <= MAX_COUNT


def _episode_problems(label: str, block: Any, required: bool) -> list[str]:
    if not isinstance(block, dict):
        return [f"{label}: not an object"]
    r, ln = block.get("returns"), block.get("lengths")
    if not isinstance(r, list) or not isinstance(ln, list):
        return [f"{label}: returns and lengths must be lists"]
    out = []
    if required and not r:
        out.append(f"{label}: no episodes")
    if len(r) != len(ln):
        out.append(f"{label}: {len(r)} returns but {len(ln)} lengths")
    # One message per list: a broken list of 100 numbers is one problem.
    for k, x in enumerate(r):
        if not _is_number(x):
            out.append(f"{label}: returns[{k}] = {x!r} is not a finite number")
            break
    for k, x in enumerate(ln):
        if not _is_pos_int(x):
            big = isinstance(x, int) and not isinstance(x, bool) and x > MAX_COUNT
            out.append(f"{label}: lengths[{k}] = {x!r} is "
                       + (f"larger than {MAX_COUNT}" if big else "not a positive integer"))
            break
    return out


def validate_bank(obj: Any, path: str | os.PathLike[str], budget: int | None = None) -> list[str]:
    """Every rule of ``o2o-curve-bank/1`` that ``obj`` (parsed JSON) breaks.

    Messages start with ``path`` and name the candidate (index and name) and
    the checkpoint at fault, in the wording of ``tools/validate_bank.py``.
    With ``budget``, a bank too short for it is a problem too.
    """
    path = str(path)
    if not isinstance(obj, dict):
        return [f"{path}: not a JSON object (got {type(obj).__name__})"]
    out: list[str] = []
    if obj.get("format") != FORMAT:
        out.append(f"{path}: format is {obj.get('format')!r}, expected {FORMAT!r}")
    for key in ("finetune_steps", "eval_steps"):
        v = obj.get(key)
        if not _is_pos_int(v):
            big = isinstance(v, int) and not isinstance(v, bool) and v > MAX_COUNT
            out.append(f"{path}: {key} must be a positive integer{f' <= {MAX_COUNT}' if big else ''}, got {v!r}")
    for key in ("behavior_value", "random_value"):
        if not _is_number(obj.get(key)):
            out.append(f"{path}: {key} must be a finite number, got {obj.get(key)!r}")
    cands = obj.get("candidates")
    if not isinstance(cands, list) or not cands:
        out.append(f"{path}: candidates must be a non-empty list")
        return out
    n_ckpt: int | None = None
    seen: dict[str, int] = {}
    for i, c in enumerate(cands):
        if isinstance(c, dict) and isinstance(c.get("name"), str):
            if c["name"] in seen:
                out.append(f"{path}: candidate {i} ({c['name']}): name already used by candidate "
                           f"{seen[c['name']]}")
            seen.setdefault(c["name"], i)
        name = c.get("name", "?") if isinstance(c, dict) else "?"
        where = f"{path}: candidate {i} ({name})"
        if not isinstance(c, dict):
            out.append(f"{where}: not an object")
            continue
        if not isinstance(c.get("name"), str) or not c["name"]:
            out.append(f"{where}: name must be a non-empty string")
        if not _is_number(c.get("ope")):
            out.append(f"{where}: ope must be a finite number, got {c.get('ope')!r}")
        ck = c.get("checkpoints")
        if not isinstance(ck, list) or not ck:
            out.append(f"{where}: checkpoints must be a non-empty list")
            continue
        if n_ckpt is None:
            n_ckpt = len(ck)
        elif len(ck) != n_ckpt:
            out.append(f"{where}: has {len(ck)} checkpoints, candidate 0 has {n_ckpt}")
        for j, p in enumerate(ck):
            label = f"{where} checkpoint {j}"
            if not isinstance(p, dict):
                out.append(f"{label}: not an object")
                continue
            out.extend(_episode_problems(label, p, required=True))
            train = p.get("train")
            if train is None:
                continue
            if j == 0:
                out.append(f"{label} train: train is only allowed for j >= 1")
                continue
            out.extend(_episode_problems(f"{label} train", train, required=False))
    out.extend(_probe_problems(path, obj, cands))
    if budget is not None and n_ckpt is not None and _is_pos_int(obj.get("finetune_steps")):
        need = budget // obj["finetune_steps"] + 1
        if n_ckpt < need:
            out.append(f"{path}: budget {budget} needs {need} checkpoints, the bank has {n_ckpt}")
    return out


def _vectors(x: Any, what: str) -> tuple[str | None, int | None]:
    """A non-empty list of equally long, non-empty lists of finite numbers? (problem, width)."""
    if not isinstance(x, list) or not x:
        return f"{what} must be a non-empty list", None
    width = None
    for k, v in enumerate(x):
        if not isinstance(v, list) or not v or not all(_is_number(e) for e in v):
            return f"{what}[{k}] is not a non-empty list of finite numbers", None
        if width is None:
            width = len(v)
        elif len(v) != width:
            return f"{what}[{k}] has length {len(v)}, {what}[0] has {width}", None
    return None, width


def _probe_problems(path: str, obj: dict[str, Any], cands: list[Any]) -> list[str]:
    """The optional ``probe_states`` / ``probe_actions`` rules of the format."""
    ps = obj.get("probe_states")
    has_actions = [i for i, c in enumerate(cands) if isinstance(c, dict) and "probe_actions" in c]
    if ps is None:
        return [f"{path}: candidate {i}: probe_actions without probe_states" for i in has_actions]
    bad, _ = _vectors(ps, "probe_states")
    if bad:
        return [f"{path}: {bad}"]
    out = []
    if len(ps) > 1024:
        out.append(f"{path}: probe_states has {len(ps)} states, at most 1024")
    width = None
    for i in has_actions:
        a = cands[i]["probe_actions"]
        bad, w = _vectors(a, "probe_actions")
        if bad:
            out.append(f"{path}: candidate {i}: {bad}")
            continue
        if len(a) != len(ps):
            out.append(f"{path}: candidate {i}: {len(a)} probe_actions for {len(ps)} probe_states")
        if width is None:
            width = w
        elif w != width:
            out.append(f"{path}: candidate {i}: probe_actions of length {w}, others {width}")
    return out


def _raise_first(problems: Sequence[str]) -> None:
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise BankError(problems[0] + more)


# -- dict conversion ----------------------------------------------------------
def _episodes_from(block: dict[str, Any], keep_extra: bool) -> Episodes:
    extra = {k: v for k, v in block.items() if k not in _EPISODE_KEYS} if keep_extra else {}
    return Episodes(np.array(block["returns"], dtype=np.float64),
                    np.array(block["lengths"], dtype=np.int64), extra)


def _episodes_to(ep: Episodes) -> dict[str, Any]:
    return {"returns": ep.returns.tolist(), "lengths": ep.lengths.tolist()}


def _merge(known: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    # Known fields win; an unknown field never shadows one this module writes.
    out = dict(known)
    for k, v in extra.items():
        out.setdefault(k, v)
    return out


def bank_from_dict(obj: Any, path: str | os.PathLike[str] | None = None) -> CurveBank:
    """Build a :class:`CurveBank` from parsed JSON, validating it first.

    Unknown fields, at any level, are kept in the ``extra`` dictionaries.

    Raises
    ------
    BankError
        With the first problem found (see :func:`validate_bank`).
    """
    where = str(path) if path is not None else "<curve bank>"
    _raise_first(validate_bank(obj, where))
    extra = {k: v for k, v in obj.items() if k not in _BANK_KEYS}
    seed = obj.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        # Not ours to reject (the format does not type it): keep it verbatim.
        extra["seed"], seed = seed, None
    cands = []
    for c in obj["candidates"]:
        c_extra = {k: v for k, v in c.items() if k not in _CANDIDATE_KEYS}
        hparams = c.get("hparams", {})
        if not isinstance(hparams, dict):
            c_extra["hparams"], hparams = hparams, {}
        checkpoints = []
        for p in c["checkpoints"]:
            train = p.get("train")
            checkpoints.append(
                BankCheckpoint(
                    eval=_episodes_from(p, keep_extra=False),
                    train=None if train is None else _episodes_from(train, keep_extra=True),
                    extra={k: v for k, v in p.items() if k not in (*_EPISODE_KEYS, "train")},
                )
            )
        algo = c.get("algo")
        cands.append(
            BankCandidate(
                name=c["name"],
                algo="" if algo is None else str(algo),
                hparams=dict(hparams),
                ope=float(c["ope"]),
                checkpoints=checkpoints,
                extra=c_extra,
            )
        )
    env, dataset = obj.get("env"), obj.get("dataset")
    return CurveBank(
        env="" if env is None else str(env),
        dataset="" if dataset is None else str(dataset),
        seed=seed,
        finetune_steps=obj["finetune_steps"],
        eval_steps=obj["eval_steps"],
        behavior_value=float(obj["behavior_value"]),
        random_value=float(obj["random_value"]),
        candidates=cands,
        extra=extra,
        path=None if path is None else str(path),
    )


def bank_to_dict(bank: CurveBank) -> dict[str, Any]:
    """The JSON object of ``bank`` (``extra`` fields included)."""
    cands = []
    for c in bank.candidates:
        ckpts = []
        for p in c.checkpoints:
            d = _episodes_to(p.eval)
            if p.train is not None:
                d["train"] = _merge(_episodes_to(p.train), p.train.extra)
            ckpts.append(_merge(d, p.extra))
        known: dict[str, Any] = {"name": c.name, "algo": c.algo}
        if c.hparams or "hparams" not in c.extra:
            known["hparams"] = dict(c.hparams)
        known.update(ope=float(c.ope), checkpoints=ckpts)
        cands.append(_merge(known, c.extra))
    top: dict[str, Any] = {"format": FORMAT, "env": bank.env, "dataset": bank.dataset}
    if bank.seed is not None:
        top["seed"] = int(bank.seed)
    top.update(
        finetune_steps=int(bank.finetune_steps),
        eval_steps=int(bank.eval_steps),
        behavior_value=float(bank.behavior_value),
        random_value=float(bank.random_value),
        candidates=cands,
    )
    return _merge(top, bank.extra)


# -- files --------------------------------------------------------------------
def _json_default(o: Any) -> Any:
    # numpy scalars and arrays sneak into hparams/extra; write them as plain JSON.
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def read_bank_json(path: str | os.PathLike[str]) -> Any:
    """Parse a bank file (``.json``, or gzip-compressed ``.json.gz``) without validating it.

    Raises
    ------
    BankError
        If the file is missing, unreadable, not gzip (``.gz``) or not JSON.
    """
    p = str(path)
    try:
        data = Path(p).read_bytes()
    except FileNotFoundError:
        raise BankError(f"{p}: cannot read: no such file") from None
    except OSError as e:
        raise BankError(f"{p}: cannot read: {e.strerror or e}") from None
    if p.endswith(".gz"):
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError) as e:
            raise BankError(f"{p}: cannot read: not a valid gzip file ({e})") from None
    elif data[:2] == b"\x1f\x8b":
        raise BankError(f"{p}: cannot read: the file is gzip-compressed; name it *.json.gz")
    try:
        return json.loads(data.decode("utf-8"))
    except RecursionError:
        raise BankError(f"{p}: cannot read: JSON nested too deeply") from None
    except UnicodeDecodeError as e:
        raise BankError(f"{p}: cannot read: not UTF-8 text ({e.reason} at byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise BankError(
            f"{p}: cannot read: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from None


def load_bank(path: str | os.PathLike[str]) -> CurveBank:
    """Read and validate a curve bank (``.json`` or ``.json.gz``).

    Raises
    ------
    BankError
        If the file cannot be read or breaks a rule of the format; the
        message names the file, candidate and checkpoint of the first problem.
    """
    return bank_from_dict(read_bank_json(path), str(path))


def write_bank(bank: CurveBank, path: str | os.PathLike[str]) -> Path:
    """Write ``bank`` as JSON (gzip-compressed if ``path`` ends with ``.gz``), atomically.

    The bank is validated first, so an invalid bank never reaches the disk.

    Raises
    ------
    BankError
        If the bank breaks a rule of the format or an extra field is not
        JSON-serialisable.
    """
    out = Path(path)
    obj = bank_to_dict(bank)
    _raise_first(validate_bank(obj, str(out)))
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as e:
        raise BankError(f"{out}: cannot write: {e}") from None
    data = text.encode("utf-8")
    if str(out).endswith(".gz"):
        data = gzip.compress(data, compresslevel=6, mtime=0)  # mtime=0: reproducible bytes
    atomic_write_bytes(out, data)
    return out


# -- replay ---------------------------------------------------------------------
def _probe(actions: Any) -> tuple[float, ...] | None:
    """A candidate's ``probe_actions`` flattened (validated by :func:`validate_bank`)."""
    if actions is None:
        return None
    return tuple(float(x) for row in actions for x in row)


class BankArena(Arena):
    """An :class:`~o2o_select.core.arena.Arena` that replays a curve bank.

    Fine-tuning moves a candidate to its next recorded checkpoint; an
    evaluation of ``pi^i_j`` for ``steps`` transitions draws checkpoint ``j``'s
    episodes in random order without replacement until their lengths reach
    ``steps`` (at least one; all if they run out) and returns their mean.

    Parameters
    ----------
    bank
        The curve bank; it must be long enough for ``ledger.limit``.
    ledger
        The budget ledger (charged by the base class).
    rng
        Generator (or seed) for the evaluation draws.
    """

    has_oracle = True

    def __init__(
        self,
        bank: CurveBank,
        ledger: BudgetLedger,
        rng: np.random.Generator | int,
    ) -> None:
        bank.check_budget(ledger.limit)
        infos = [
            CandidateInfo(i, c.name, c.ope, c.algo, dict(c.hparams), _probe(c.extra.get("probe_actions")))
            for i, c in enumerate(bank.candidates)
        ]
        super().__init__(infos, bank.behavior_value, bank.finetune_steps, bank.eval_steps, ledger)
        self.bank = bank
        self.random_value = float(bank.random_value)
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._values = bank.values()

    def true_value(self, i: int, j: int) -> float:
        """True value ``v^i_j`` recorded in the bank."""
        return float(self._values[i, j])

    def train_returns(self, i: int, j: int) -> tuple[float, ...]:
        """The checkpoint's recorded ``train`` block returns (``()`` if none)."""
        tr = self.bank.candidates[i].checkpoints[j].train
        return () if tr is None else tuple(float(x) for x in tr.returns)

    def _finetune(self, i: int) -> None:
        nxt = self._checkpoint[i] + 1
        if nxt >= self.bank.n_checkpoints:
            raise BankError(
                f"{self.bank.where}: candidate {i} ({self.candidates[i].name}) checkpoint {nxt}: "
                f"not recorded, the bank has {self.bank.n_checkpoints} checkpoints"
            )

    def _evaluate(self, i: int, j: int, steps: int) -> tuple[float, ...]:
        ep = self.bank.candidates[i].checkpoints[j].eval
        order = self.rng.permutation(len(ep))
        reached = np.cumsum(ep.lengths[order])
        # First prefix whose lengths reach ``steps``; all episodes if none does.
        n = min(int(np.searchsorted(reached, steps, side="left")) + 1, len(ep))
        drawn = ep.returns[order[:n]]
        return float(drawn.mean()), n, float(drawn.std())
