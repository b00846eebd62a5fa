"""The ``o2o`` command line (typer).

Every sub-command lives in its own module and imports heavy libraries (d3rlpy,
torch, gymnasium, matplotlib, ray) inside its function body, so that
``o2o replay`` stays light.  User errors (:class:`~o2o_select.core.errors.O2OError`)
are printed as one line ``error: ...`` with exit status 2, never a traceback.
"""

from __future__ import annotations

import sys

import typer

from o2o_select.core.errors import O2OError

app = typer.Typer(
    name="o2o",
    help="Adaptive policy selection and fine-tuning under interaction budgets (O2O-RL).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    # Imported for their side effect of adding commands to ``app``.
    from o2o_select.cli import (  # noqa: F401
        bank,
        bankbuild,
        compare,
        dataset,
        experiment,
        replay,
        run,
    )


def main(argv: list[str] | None = None) -> int:
    """Console entry point: run the app, turning user errors into one line."""
    _register()
    from o2o_select.cli.replay import expand_multi_options

    args = expand_multi_options(list(sys.argv[1:] if argv is None else argv))
    try:
        # standalone_mode=False makes click *return* typer.Exit codes.
        rc = app(args=args, standalone_mode=False, prog_name="o2o")
    except O2OError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:  # e.g. unwritable --out, unparsable file
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as e:
        return int(e.code or 0) if not isinstance(e.code, str) else 1
    except Exception as e:  # click usage errors arrive here with standalone_mode=False
        import click

        if isinstance(e, click.exceptions.ClickException):
            e.show()
            return e.exit_code
        if isinstance(e, click.exceptions.Abort):
            print("aborted", file=sys.stderr)
            return 1
        raise
    return rc if isinstance(rc, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
