"""The rules of ``o2o-curve-bank/1``, checked on parsed JSON: every problem, in one message each."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from typing import Any

from o2o_select.core.bank.model import FORMAT
from o2o_select.core.checks import is_int, is_positive_int
from o2o_select.core.errors import BankError

#: Largest count (steps, lengths) a bank may state: far beyond any real run, and
#: small enough that sums over a bank stay exact in int64 and float64.
MAX_COUNT = 10**12
#: Largest magnitude of a value (return, OPE estimate) a bank may state: returns of
#: real envs are below 10^6; beyond 10^15 the squares and sums of replay
#: statistics overflow or lose every digit (1.7e308 gave ``nan ± nan`` tables).
MAX_MAGNITUDE = 1e15
#: Most dataset states a bank's ``probe_states`` may hold (``[bank] probe_states``' bound).
MAX_PROBE_STATES = 1024


def _is_number(x: Any) -> bool:
    if isinstance(x, bool) or not isinstance(x, int | float):
        return False
    try:
        return math.isfinite(x) and abs(x) <= MAX_MAGNITUDE
    except OverflowError:  # an int beyond float range (e.g. 10**400)
        return False


def _huge(x: Any) -> str:
    """`` (beyond ±1e15)`` for a finite number too large for :func:`_is_number`, else ``""``."""
    try:
        big = isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
    except OverflowError:
        return ""
    return f" (beyond ±{MAX_MAGNITUDE:.0e})" if big and abs(x) > MAX_MAGNITUDE else ""


def _is_pos_int(x: Any) -> bool:
    return is_positive_int(x) and x <= MAX_COUNT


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
            out.append(f"{label}: returns[{k}] = {x!r} is not a finite number{_huge(x)}")
            break
    for k, x in enumerate(ln):
        if not _is_pos_int(x):
            big = is_int(x, MAX_COUNT + 1)
            out.append(
                f"{label}: lengths[{k}] = {x!r} is "
                + (f"larger than {MAX_COUNT}" if big else "not a positive integer")
            )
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
            big = is_int(v, MAX_COUNT + 1)
            out.append(
                f"{path}: {key} must be a positive integer"
                f"{f' <= {MAX_COUNT}' if big else ''}, got {v!r}"
            )
    for key in ("behavior_value", "random_value"):
        if not _is_number(obj.get(key)):
            out.append(
                f"{path}: {key} must be a finite number, got {obj.get(key)!r}{_huge(obj.get(key))}"
            )
    cands = obj.get("candidates")
    if not isinstance(cands, list) or not cands:
        out.append(f"{path}: candidates must be a non-empty list")
        return out
    n_ckpt: int | None = None
    seen: dict[str, int] = {}
    for i, c in enumerate(cands):
        if isinstance(c, dict) and isinstance(c.get("name"), str):
            if c["name"] in seen:
                out.append(
                    f"{path}: candidate {i} ({c['name']}): name already used by candidate "
                    f"{seen[c['name']]}"
                )
            seen.setdefault(c["name"], i)
        name = c.get("name", "?") if isinstance(c, dict) else "?"
        where = f"{path}: candidate {i} ({name})"
        if not isinstance(c, dict):
            out.append(f"{where}: not an object")
            continue
        if not isinstance(c.get("name"), str) or not c["name"]:
            out.append(f"{where}: name must be a non-empty string")
        if not _is_number(c.get("ope")):
            out.append(
                f"{where}: ope must be a finite number, got {c.get('ope')!r}{_huge(c.get('ope'))}"
            )
        out.extend(_estimate_problems(where, c.get("estimates")))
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


#: An estimate's name (``estimates``): 1-64 letters, digits, ``-``, ``_`` and ``.``.
ESTIMATE_NAME = re.compile(r"[A-Za-z0-9._-]{1,64}")


def _estimate_problems(where: str, est: Any) -> list[str]:
    """The optional ``estimates`` object's problems: names as the format allows, finite values."""
    if est is None:
        return []
    if not isinstance(est, dict):
        return [f"{where}: estimates must be an object of name -> number"]
    out = []
    for k, v in est.items():
        if not (isinstance(k, str) and ESTIMATE_NAME.fullmatch(k)):
            out.append(f"{where}: estimates: bad name {k!r}")
        if not _is_number(v):
            out.append(f"{where}: estimates[{k!r}] must be a finite number, got {v!r}{_huge(v)}")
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
    if len(ps) > MAX_PROBE_STATES:
        out.append(f"{path}: probe_states has {len(ps)} states, at most {MAX_PROBE_STATES}")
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


def raise_first(problems: Sequence[str]) -> None:
    """Raise the first of ``problems`` (with how many more there are); nothing if none.

    Raises
    ------
    BankError
        If ``problems`` is not empty.
    """
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise BankError(problems[0] + more)
