"""Options shared by several ``o2o`` commands (Algorithm 1's forecast settings)."""

from __future__ import annotations

from typing import Annotated

import typer

from o2o_select.core.errors import O2OError

ModelOpt = Annotated[
    str,
    typer.Option(
        "--model",
        help="Forecast model: ar<p>-const, ar<p>-arch<q>, ar<p>-garch<p><q> (paper: ar2-arch1).",
    ),
]
SimulationsOpt = Annotated[
    int, typer.Option("--simulations", help="R, simulated paths per forecast (paper: 100).")
]
QuantileOpt = Annotated[float, typer.Option("--quantile", help="UCB percentile (paper: 95).")]
PseudoOpt = Annotated[
    int, typer.Option("--pseudo-obs", help="Pseudo-observations of v_B (paper: 5).")
]
MaxRootOpt = Annotated[
    float,
    typer.Option(
        "--max-root", help="AR spectral radius above which the fallback bound is used (inf: never)."
    ),
]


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
