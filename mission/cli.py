"""The `avops` entry point: run the typer app and map errors to exit codes (2 bad input, 1 outcome)."""

from __future__ import annotations

import sys

import click

from mission.cliapp import app

# Each module registers its subcommands on `app` when imported.
from mission.commands import aircraft, batch, dispatch, files, logs, plan, run, times, vehicle  # noqa: F401,E402


def main(argv: list[str] | None = None) -> None:
    """Run avops with `argv` (default: sys.argv[1:]) and exit with its code."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        result = app(args=args, prog_name="avops", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except (click.exceptions.Abort, KeyboardInterrupt):
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except Exception as exc:  # mapped at the boundary; library code never exits
        if debug:
            raise
        code = getattr(exc, "exit_code", None)
        if code is None:
            print(f"internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)", file=sys.stderr)
            sys.exit(3)
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        sys.exit(code)
    sys.exit(result if isinstance(result, int) else 0)


if __name__ == "__main__":
    main()
