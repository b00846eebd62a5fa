"""Options shared by several ``o2o`` commands (Algorithm 1's forecast settings)."""

from __future__ import annotations

from typing import Annotated

import typer

ModelOpt = Annotated[str, typer.Option("--model", help="Forecast model: ar<p>-const, ar<p>-arch<q>, ar<p>-garch<p><q> (paper: ar2-arch1).")]
SimulationsOpt = Annotated[int, typer.Option("--simulations", help="R, simulated paths per forecast (paper: 100).")]
QuantileOpt = Annotated[float, typer.Option("--quantile", help="UCB percentile (paper: 95).")]
PseudoOpt = Annotated[int, typer.Option("--pseudo-obs", help="Pseudo-observations of v_B (paper: 5).")]
MaxRootOpt = Annotated[float, typer.Option("--max-root", help="AR spectral radius above which the fallback bound is used (inf: never).")]
