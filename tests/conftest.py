import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

# Keep BLAS single-threaded in tests: two cores, parallel pytest workers.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.dont_write_bytecode = True


#: The curve-bank contract's own checker (``../shared/curve-bank.md``): beside the checkout, or
#: in this project's shared folder.  A user's machine may have neither.
CHECKERS = (
    Path(__file__).resolve().parents[2] / "shared" / "tools" / "validate_bank.py",
    Path("/work/shared/tools/validate_bank.py"),
)


@pytest.fixture(scope="session")
def shared_checker_or_none() -> Path | None:
    """The contract's checker script, or ``None`` where it is absent."""
    return next((p for p in CHECKERS if p.is_file()), None)


@pytest.fixture(scope="session")
def shared_checker() -> Path:
    """The contract's checker script; the test is skipped where it is absent (nothing to
    compare the package's validator with on a machine without ``../shared``)."""
    found = next((p for p in CHECKERS if p.is_file()), None)
    if found is None:
        pytest.skip(f"the curve-bank checker is not here ({', '.join(map(str, CHECKERS))})")
    return found


@pytest.fixture
def check_banks(shared_checker_or_none: Path | None) -> Callable[..., None]:
    """``check(paths, budget=None)``: assert that bank files pass the contract's checker.

    The shared checker runs where it exists; elsewhere (a fresh machine without
    ``../shared``) the package's :func:`~o2o_select.core.bank.validate_bank`, which
    implements the same rules in the same words, checks them instead, so the assertion
    is made either way.
    """
    import subprocess

    from o2o_select.core.bank import read_bank_json, validate_bank

    checker = shared_checker_or_none

    def check(paths: Sequence[str | Path], budget: int | str | None = None) -> None:
        if checker is not None:
            extra = ["--budget", str(budget)] if budget is not None else []
            args = [sys.executable, str(checker), *map(str, paths), *extra]
            r = subprocess.run(args, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stdout + r.stderr
            return
        b = int(budget) if budget is not None else None
        for p in paths:
            assert validate_bank(read_bank_json(p), str(p), b) == [], p

    return check
