"""Curve banks (format ``o2o-curve-bank/1``): read, check, write and replay.

A curve bank records every candidate's evaluation episodes at every
fine-tuning checkpoint for one (environment, dataset, seed); the contract is
``docs/curve-bank.md``.  :class:`BankArena` replays a bank exactly, so every
selection strategy can be scored cheaply against the known oracle.

One module per idea; this package re-exports their public names:

* :mod:`~o2o_select.core.bank.model` -- the format's model (:class:`CurveBank` and its parts);
* :mod:`~o2o_select.core.bank.validate` -- the format's rules (:func:`validate_bank`);
* :mod:`~o2o_select.core.bank.jsonio` -- dict conversion and ``.json[.gz]`` files;
* :mod:`~o2o_select.core.bank.arena` -- :class:`BankArena`.
"""

from o2o_select.core.bank.arena import BankArena
from o2o_select.core.bank.jsonio import (
    bank_from_dict,
    bank_to_dict,
    load_bank,
    read_bank_json,
    write_bank,
)
from o2o_select.core.bank.model import (
    FORMAT,
    BankCandidate,
    BankCheckpoint,
    CurveBank,
    Episodes,
    normalised_score,
)
from o2o_select.core.bank.validate import MAX_COUNT, validate_bank
from o2o_select.core.errors import BankError

__all__ = [
    "FORMAT",
    "MAX_COUNT",
    "BankArena",
    "BankCandidate",
    "BankCheckpoint",
    "BankError",
    "CurveBank",
    "Episodes",
    "bank_from_dict",
    "bank_to_dict",
    "load_bank",
    "normalised_score",
    "read_bank_json",
    "validate_bank",
    "write_bank",
]
