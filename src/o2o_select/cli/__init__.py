"""The ``o2o`` command line (typer).

Every sub-command lives in its own module and imports heavy libraries (d3rlpy,
torch, gymnasium, matplotlib, ray) inside its function body, so that
``o2o replay`` stays light.  User errors (:class:`~o2o_select.core.errors.O2OError`)
are printed as one line ``error: ...`` with exit status 2, never a traceback;
so are usage errors (unknown command or option, missing argument or value,
wrong type), as click's usual ``Usage: ... Error: ...`` message.
"""

from __future__ import annotations

import importlib
import sys
from importlib import metadata
from typing import Annotated, Any

import typer

from o2o_select.core import escape
from o2o_select.core.errors import O2OError

app = typer.Typer(
    name="o2o",
    help="Adaptive policy selection and fine-tuning under interaction budgets (O2O-RL).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


#: Distributions ``o2o --version`` reports, in order (read from metadata: no imports).
VERSION_DISTRIBUTIONS = ("o2o-select", "d3rlpy", "arch", "torch", "gymnasium", "numpy", "typer")

#: Modules that may define the click exceptions typer raises: typer >= 0.26 vendors
#: click as ``typer._click``, older typers raise the separate ``click`` package's.
_CLICK_EXCEPTION_MODULES = ("typer._click.exceptions", "typer.exceptions", "click.exceptions")


def versions() -> dict[str, str]:
    """Installed versions of o2o-select and the libraries its results depend on.

    Returns
    -------
    dict of str to str
        Distribution name -> version (``"not installed"`` where absent), for
        :data:`VERSION_DISTRIBUTIONS`, then ``python``.  Read with
        :mod:`importlib.metadata`, so nothing (torch in particular) is imported.
    """
    out: dict[str, str] = {}
    for name in VERSION_DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = sys.version.split()[0]
    out.update(numerics())
    return out


def numerics() -> dict[str, str]:
    """The CPU and the BLAS numpy calls (library, version, kernel, threads).

    ``ours``'s forecasts are maximum-likelihood fits whose last digits follow the BLAS
    kernel and thread count, so a replay can differ between machines
    (``benchmarks/results/replay-drift.md``): a bug report about a replay needs these.
    """
    import numpy  # noqa: F401  (loads the BLAS that threadpoolctl reports)
    from threadpoolctl import threadpool_info

    blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    desc = ", ".join(
        f"{i.get('internal_api')} {i.get('version')} "
        f"({i.get('architecture') or 'kernel unknown'}, {i.get('num_threads')} threads)"
        for i in blas[:1]
    )
    return {"cpu": cpu_name(), "blas": desc or "not found"}


def cpu_name() -> str:
    """The CPU's model name (Linux's ``/proc/cpuinfo``), else what :mod:`platform` says."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def format_versions(vers: dict[str, str]) -> str:
    """``name version`` lines, the names padded to one width."""
    width = max(len(k) for k in vers)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in vers.items())


def _print_version(value: bool) -> None:
    if value:
        typer.echo(format_versions(versions()))
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            is_eager=True,
            callback=_print_version,
            help="Print the versions of o2o-select, d3rlpy, arch, torch, gymnasium, numpy, "
            "typer and Python, the CPU and the BLAS, and exit.",
        ),
    ] = False,
) -> None:
    # The group's own options; the help text is the app's.
    pass


def _click_classes(name: str) -> tuple[type[BaseException], ...]:
    """Every class called ``name`` (``ClickException``, ``Abort``) of the clicks present.

    Parameters
    ----------
    name : str
        Class name looked up in each module of :data:`_CLICK_EXCEPTION_MODULES`
        that imports; none is assumed to exist.

    Returns
    -------
    tuple of type
        The distinct exception classes found (possibly empty).
    """
    found: list[type[BaseException]] = []
    for mod_name in _CLICK_EXCEPTION_MODULES:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError:
            continue
        cls = getattr(mod, name, None)
        if isinstance(cls, type) and issubclass(cls, BaseException) and cls not in found:
            found.append(cls)
    return tuple(found)


def _is_click_exception(e: BaseException) -> bool:
    """A click ``ClickException`` (from any click present): it can ``show()`` itself."""
    return (
        isinstance(e, _click_classes("ClickException"))
        and callable(getattr(e, "show", None))
        and isinstance(getattr(e, "exit_code", None), int)
    )


#: The command modules, imported in this order: ``o2o --help`` lists the commands in the
#: order they are registered (``run``, ``demo``, then ``policy``'s ``evaluate`` and ``export``).
_COMMAND_MODULES = (
    "bank",
    "bankbuild",
    "compare",
    "config",
    "dataset",
    "experiment",
    "replay",
    "run",
    "demo",
    "policy",
)


def _register() -> None:
    # Imported for their side effect of adding commands to ``app``.
    for name in _COMMAND_MODULES:
        importlib.import_module(f"o2o_select.cli.{name}")


def _multi_options_of(argv: list[str]) -> tuple[str, ...]:
    """The options of ``argv``'s command that take several values (``multiple=True``).

    Only those are rewritten from ``--opt a b`` to ``--opt a --opt b``: a command
    whose ``--budget`` takes one value then sees ``--budget 100 150`` as an extra
    argument and refuses it (a usage error, exit 2) instead of keeping the last.
    """
    from o2o_select.cli.replay import MULTI_VALUE_OPTIONS

    cmd: Any = typer.main.get_command(app)
    for tok in argv:
        sub = getattr(cmd, "commands", None)
        if sub is None or tok.startswith("-"):
            if sub is None:
                break
            continue
        if tok not in sub:
            break
        cmd = sub[tok]
    if getattr(cmd, "commands", None) is not None:
        return ()
    multi = {o for p in cmd.params if getattr(p, "multiple", False) for o in p.opts}
    return tuple(o for o in MULTI_VALUE_OPTIONS if o in multi)


def _second_budget(argv: list[str], multi: tuple[str, ...]) -> str | None:
    """A usage error for ``--budget A B`` where the command takes one budget, else ``None``.

    Without it, a command with a list of paths would read ``B`` as one more path.
    """
    from o2o_select.cli.replay import BUDGET_OPTIONS

    if "--budget" in multi:
        return None
    for k, tok in enumerate(argv[:-2]):
        if tok in BUDGET_OPTIONS and argv[k + 2].replace("_", "").isdigit():
            return f"{tok} takes one value here; got a second one ({argv[k + 2]})"
    return None


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the app, turning user errors into one line."""
    _register()
    from o2o_select.cli.replay import expand_multi_options

    raw = list(sys.argv[1:] if argv is None else argv)
    multi = _multi_options_of(raw)
    second = _second_budget(raw, multi)
    if second is not None:
        print(f"error: {escape.terminal(second)}", file=sys.stderr)
        return 2
    args = expand_multi_options(raw, multi)
    try:
        # standalone_mode=False makes click *return* typer.Exit codes.
        rc = app(args=args, standalone_mode=False, prog_name="o2o")
    except O2OError as e:  # names and paths in it are free text: no raw control characters
        print(f"error: {escape.terminal(e)}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:  # e.g. unwritable --out, unparsable file
        print(f"error: {escape.terminal(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:
        return int(e.code or 0) if not isinstance(e.code, str) else 1
    except Exception as e:  # click usage errors arrive here with standalone_mode=False
        if _is_click_exception(e):
            e.show()  # type: ignore[attr-defined]
            return int(e.exit_code)  # type: ignore[attr-defined]
        if isinstance(e, _click_classes("Abort")):
            print("aborted", file=sys.stderr)
            return 1
        raise
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
