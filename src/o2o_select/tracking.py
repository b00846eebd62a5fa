"""Trackers: a selection's online steps where practitioners already look.

Each :class:`~o2o_select.core.selection.StepLog` becomes scalars at step
``seq``: ``o2o/estimate`` (the step's value estimate), ``o2o/ucb`` (the
forecast upper bound, where the strategy keeps one), ``o2o/spent`` (budget
spent), ``o2o/switch`` (1 when the step moved to another candidate),
``o2o/candidate`` (its index) and ``o2o/checkpoint``; the selected policy is
logged once at the end.  The libraries do the writing: TensorBoard through
``torch.utils.tensorboard`` (the ``tensorboard`` extra), MLflow through
``mlflow.MlflowClient`` on a local file store (the ``mlflow`` extra, which
``mlflow-skinny`` satisfies).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from o2o_select.core.errors import ConfigError
from o2o_select.core.selection import StepLog
from o2o_select.core.strategies.base import SelectionResult

#: The names ``tracker=`` and ``o2o run --tracker`` accept.
TRACKERS = ("tensorboard", "mlflow")


def _scalars(step: StepLog) -> dict[str, float]:
    out = {
        "o2o/spent": float(step.spent),
        "o2o/switch": float(step.switch),
        "o2o/candidate": float(step.index),
        "o2o/checkpoint": float(step.checkpoint),
    }
    if step.estimate is not None:
        out["o2o/estimate"] = float(step.estimate)
    if step.ucb is not None:
        out["o2o/ucb"] = float(step.ucb)
    return out


class TensorBoardTracker:
    """Writes a selection's steps as TensorBoard scalars (``torch.utils.tensorboard``).

    Parameters
    ----------
    log_dir : str or Path, optional
        The event files' folder (default: ``SummaryWriter``'s own,
        ``runs/<time>_<host>``).
    """

    def __init__(self, log_dir: str | Path | None = None) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ConfigError(
                "tracker 'tensorboard' needs torch and tensorboard: "
                "pip install 'o2o-select[rl,tensorboard]'"
            ) from None
        self.writer = SummaryWriter(log_dir=None if log_dir is None else str(log_dir))

    def log_step(self, step: StepLog) -> None:
        """One scalar per quantity at global step ``step.seq``."""
        for tag, v in _scalars(step).items():
            self.writer.add_scalar(tag, v, global_step=step.seq)

    def log_result(self, result: SelectionResult) -> None:
        """The selected policy, as text and its estimate as a scalar."""
        self.writer.add_text(
            "o2o/selected",
            f"{result.strategy}: {result.name} checkpoint {result.checkpoint} "
            f"(spent {result.spent} of {result.budget})",
        )
        if result.estimate is not None:
            self.writer.add_scalar("o2o/selected_estimate", float(result.estimate))

    def close(self) -> None:
        """Flush and close the event file."""
        self.writer.close()


class MLflowTracker:
    """Logs a selection's steps as MLflow metrics of one run.

    Parameters
    ----------
    tracking_dir : str or Path, optional
        A local file store (default ``mlruns/``), or a tracking URI as is
        (``sqlite:///mlflow.db``, ``http://host:5000``).  MLflow 3 keeps its
        file store in maintenance mode and refuses it unless
        ``MLFLOW_ALLOW_FILE_STORE`` is set; for a local folder this tracker
        sets it (where unset), since a folder next to the run is what it was asked for.
    experiment : str
        The MLflow experiment (made if missing).
    run_name : str, optional
        The run's name (the strategy, from the API).
    """

    def __init__(
        self,
        tracking_dir: str | Path | None = None,
        experiment: str = "o2o-select",
        run_name: str | None = None,
    ) -> None:
        try:
            from mlflow import MlflowClient
        except ImportError:
            raise ConfigError(
                "tracker 'mlflow' needs mlflow: pip install 'o2o-select[mlflow]'"
            ) from None
        where = str(tracking_dir or "mlruns")
        if "://" in where:
            uri = where
        else:
            uri = Path(where).resolve().as_uri()
            os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        self.client = MlflowClient(tracking_uri=uri)
        found = self.client.get_experiment_by_name(experiment)
        exp_id = found.experiment_id if found else self.client.create_experiment(experiment)
        self.run_id: str = self.client.create_run(exp_id, run_name=run_name).info.run_id

    def log_step(self, step: StepLog) -> None:
        """One metric per quantity at step ``step.seq``."""
        for key, v in _scalars(step).items():
            self.client.log_metric(self.run_id, key.replace("/", "."), v, step=step.seq)

    def log_result(self, result: SelectionResult) -> None:
        """The selected policy as run parameters (and its estimate as a metric)."""
        for k, v in (
            ("strategy", result.strategy),
            ("selected", result.name),
            ("checkpoint", result.checkpoint),
            ("spent", result.spent),
            ("budget", result.budget),
        ):
            self.client.log_param(self.run_id, k, v)
        if result.estimate is not None:
            self.client.log_metric(self.run_id, "o2o.selected_estimate", float(result.estimate))

    def close(self) -> None:
        """End the run."""
        self.client.set_terminated(self.run_id)


def make_tracker(name: str, where: str | Path | None = None, run_name: str | None = None) -> Any:
    """A tracker by name: ``"tensorboard"`` or ``"mlflow"``.

    Raises
    ------
    ConfigError
        An unknown name, or the library is not installed (one line naming the extra).
    """
    if name == "tensorboard":
        return TensorBoardTracker(where)
    if name == "mlflow":
        return MLflowTracker(where, run_name=run_name)
    raise ConfigError(f"unknown tracker {name!r}; choose from {', '.join(TRACKERS)}")
