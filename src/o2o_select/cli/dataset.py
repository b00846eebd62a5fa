"""``o2o dataset make|info``: make datasets with a behaviour SAC, inspect dataset files.

``make`` writes D4RL-style datasets.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from o2o_select.cli import app
from o2o_select.cli.options import ConfigOptions, parse_sizes
from o2o_select.core import escape
from o2o_select.core.configio import defaults_of
from o2o_select.core.errors import O2OError
from o2o_select.rl.datasets.config import RANDOM_STEPS_CAP, DatasetConfig  # nothing heavy
from o2o_select.rl.kinds import KINDS  # imports nothing: `o2o --help` stays light

dataset_app = typer.Typer(
    help="Offline datasets: make (behaviour SAC), inspect.", no_args_is_help=True
)
app.add_typer(dataset_app, name="dataset")


def _parse_kinds(text: str) -> list[str]:
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    for k in kinds or [text]:
        if k not in KINDS:
            raise O2OError(f"unknown dataset kind {k!r}; choose from {', '.join(KINDS)}")
    return kinds


#: ``o2o dataset make``'s recipe options: parameter -> key of the ``[dataset]`` table
#: (:class:`~o2o_select.rl.datasets.config.DatasetConfig`, the defaults' one home; the same
#: table as an experiment config's ``[dataset]``).
MAKE_OPTIONS: dict[str, tuple[str, str]] = {
    "n": ("dataset", "n_transitions"),
    "sac_steps": ("dataset", "sac_steps"),
    "hidden": ("dataset", "sac_hidden"),
    "batch_size": ("dataset", "sac_batch_size"),
    "snapshots": ("dataset", "snapshots"),
    "eval_episodes": ("dataset", "eval_episodes"),
    "random_episodes": ("dataset", "random_episodes"),
    "random_steps": ("dataset", "random_steps"),
    "max_episode_steps": ("dataset", "max_episode_steps"),
}
OPTIONS = ConfigOptions(
    MAKE_OPTIONS,
    {"dataset": defaults_of(DatasetConfig)},
    {
        "dataset.random_steps": f"unset: min({RANDOM_STEPS_CAP}, sac_steps/10)",
        "dataset.max_episode_steps": "unset: the env's time limit",
    },
    parsers={"hidden": lambda v: parse_sizes(v, "--hidden")},
)
_h = OPTIONS.help


_EnvArg = Annotated[str, typer.Argument(help="gymnasium env id, e.g. HopperBulletEnv-v0.")]
_KindArg = Annotated[
    str,
    typer.Argument(
        help=f"{', '.join(KINDS[:-1])} or {KINDS[-1]}; several comma-separated share one SAC run."
    ),
]
_OutOpt = Annotated[
    str,
    typer.Option(
        "--out",
        "-o",
        help="Output .hdf5 (D4RL format); with several kinds it must contain {kind}.",
    ),
]
_ConfigOpt = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="The recipe as a TOML file with a table dataset (the keys of an experiment "
        "config's dataset table). Options given beside it override its keys.",
    ),
]
_NOpt = Annotated[
    int | None,
    typer.Option("-n", "--n-transitions", help=_h("n", "Transitions per dataset.")),
]
_SeedOpt = Annotated[int, typer.Option(help="Master seed.")]
_SacStepsOpt = Annotated[
    int | None, typer.Option(help=_h("sac_steps", "Behaviour-SAC training env steps."))
]
_HiddenOpt = Annotated[
    str | None, typer.Option(help=_h("hidden", "SAC hidden sizes, comma-separated."))
]
_BatchSizeOpt = Annotated[int | None, typer.Option(help=_h("batch_size", "SAC batch size."))]
_SnapshotsOpt = Annotated[
    int | None,
    typer.Option(help=_h("snapshots", "SAC snapshots taken evenly over training.")),
]
_EvalEpisodesOpt = Annotated[
    int | None, typer.Option(help=_h("eval_episodes", "Episodes per snapshot evaluation."))
]
_RandomEpisodesOpt = Annotated[
    int | None,
    typer.Option(help=_h("random_episodes", "Episodes for the random policy's value.")),
]
_RandomStepsOpt = Annotated[
    int | None, typer.Option(help=_h("random_steps", "SAC uniform warm-up steps."))
]
_MaxEpisodeStepsOpt = Annotated[
    int | None, typer.Option(help=_h("max_episode_steps", "Override the env's time limit."))
]
_ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite existing output files.")]
_QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines on stderr.")]


@dataset_app.command("make")
def make(
    ctx: typer.Context,
    env: _EnvArg,
    kind: _KindArg,
    out: _OutOpt,
    config: _ConfigOpt = None,
    n: _NOpt = None,
    seed: _SeedOpt = 0,
    sac_steps: _SacStepsOpt = None,
    hidden: _HiddenOpt = None,
    batch_size: _BatchSizeOpt = None,
    snapshots: _SnapshotsOpt = None,
    eval_episodes: _EvalEpisodesOpt = None,
    random_episodes: _RandomEpisodesOpt = None,
    random_steps: _RandomStepsOpt = None,
    max_episode_steps: _MaxEpisodeStepsOpt = None,
    force: _ForceOpt = False,
    quiet: _QuietOpt = False,
) -> None:
    """Make D4RL-style datasets the D4RL way (uniform random or a behaviour SAC's snapshots)."""
    kinds = _parse_kinds(kind)
    recipe = _recipe(ctx, config)
    if len(kinds) > 1 and "{kind}" not in out:
        raise O2OError(
            f"--out {out!r}: several kinds need a '{{kind}}' placeholder in the file name"
        )
    paths = {k: Path(out.replace("{kind}", k)) for k in kinds}
    # Check the outputs before training, which may take hours.
    for p in paths.values():
        if p.exists() and not force:
            raise O2OError(f"{p}: file exists (use --force to replace it)")
        if not p.parent.exists():
            raise O2OError(f"{p}: folder {p.parent} does not exist")

    from o2o_select.rl.datasets import make_datasets, save_dataset

    # Warnings (e.g. "SAC never beat random") as one line each, not with source lines.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UserWarning)
        made = make_datasets(env, kinds, seed=seed, progress=not quiet, **recipe.make_kwargs())
    for w in caught:
        if issubclass(w.category, UserWarning):
            print(f"warning: {w.message}", file=sys.stderr)
    for k, ds in made.items():
        save_dataset(ds, paths[k], overwrite=force)
        typer.echo(
            f"{paths[k]}: {ds.n_transitions} transitions, {ds.n_episodes} episodes, "
            f"v_B {ds.behavior_value:.4g}, random {ds.provenance['random_value']:.4g}"
        )


def _recipe(ctx: typer.Context, config: Path | None) -> DatasetConfig:
    """The ``[dataset]`` table of ``--config`` (if any) with the given options over it."""
    return OPTIONS.build(ctx, config, _recipe_from)  # type: ignore[no-any-return]


def _recipe_from(raw: dict[str, Any], where: str) -> DatasetConfig:
    """A :class:`DatasetConfig` from a document's only table, ``[dataset]``."""
    from o2o_select.core.configio import from_table

    unknown = sorted(set(raw) - {"dataset"})
    if unknown:
        raise O2OError(f"{where}: unknown table {unknown[0]!r}; known: dataset")
    try:
        return from_table(  # type: ignore[no-any-return]
            DatasetConfig, raw.get("dataset", {}), "dataset", positive_ints=True
        )
    except O2OError as e:
        raise type(e)(f"{where}: {e}") from None


def _fmt_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict | list):
        return json.dumps(v, sort_keys=True)
    return str(v)


@dataset_app.command("info")
def info(
    file: Annotated[
        Path, typer.Argument(metavar="FILE", help="Dataset file (D4RL, Minari or d3rlpy HDF5).")
    ],
    env: Annotated[str | None, typer.Option(help="Also check shapes against this env id.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Summarise a dataset: format, episodes, transitions, returns, v_B, shapes, provenance."""
    from o2o_select.rl.datasets import load_dataset

    ds = load_dataset(file, env_id=env)
    d = ds.info()
    if as_json:
        typer.echo(json.dumps(d, indent=2, sort_keys=True))
        return
    r = d["returns"]
    lines = [
        f"file               {file}",
        f"format             {d['format']}",
        f"episodes           {d['episodes']} "
        f"({d['partial_episodes']} partial, left out of returns)",
        f"transitions        {d['transitions']}",
        f"returns            mean {r['mean']:.6g}  std {r['std']:.6g}  "
        f"min {r['min']:.6g}  max {r['max']:.6g}",
        f"behavior value     {d['behavior_value']:.6g}",
        f"observation shape  {tuple(d['observation_shape'])}",
        f"action shape       {tuple(d['action_shape'])}",
    ]
    if env is not None:
        lines.append(f"env check          shapes match {env}")
    prov = d["provenance"]
    lines.append("provenance" + ("" if prov else "         (none)"))
    for key in sorted(prov):
        lines.append(f"  {key:<19} {_fmt_value(prov[key])}")
    typer.echo("\n".join(escape.terminal(line) for line in lines))  # provenance is free text
