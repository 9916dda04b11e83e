"""The `avops` entry point: run the typer app and map errors to exit codes (2 bad input, 1 outcome)."""

from __future__ import annotations

import importlib
import sys

import click
import typer

from mission.cliapp import app

# subcommand -> the module of mission.commands that registers it on `app` when imported
COMMAND_MODULES = {
    "aircraft": "aircraft", "batch": "batch", "batch-run": "batch", "dispatch": "dispatch", "export": "files",
    "import": "files", "logs": "logs", "plan": "plan", "run": "run", "scenario": "scenario", "times": "times",
    "vehicle": "vehicle",
}


def register(args: list[str]) -> None:
    """Import the module of the subcommand in `args` only (all of them for help or an unknown name).

    A command's module pulls in its libraries (casadi, matplotlib, dask...); `avops vehicle`, started
    once per simulated vehicle, should not pay for the others."""
    name = next((a for a in args if not a.startswith("-")), None)
    wanted = {COMMAND_MODULES[name]} if name in COMMAND_MODULES else set(COMMAND_MODULES.values())
    for module in sorted(wanted):
        importlib.import_module(f"mission.commands.{module}")


def main(argv: list[str] | None = None) -> None:
    """Run avops with `argv` (default: sys.argv[1:]) and exit with its code."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # a bare `avops` asks what there is: the help, and success (click's no_args_is_help exits 2)
        args = ["--help"]
    debug = "--debug" in args
    register(args)
    try:
        result = app(args=args, prog_name="avops", standalone_mode=False)
    except (click.exceptions.Exit, typer.Exit) as exc:
        sys.exit(exc.exit_code)
    except (click.ClickException, typer.TyperException) as exc:
        # typer >= 0.20 raises its own copy of click's usage errors: shown alike, naming the flag
        exc.show()
        sys.exit(exc.exit_code)
    except (click.exceptions.Abort, typer.Abort, KeyboardInterrupt):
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
