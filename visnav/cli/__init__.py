"""The ``visnav`` command line.

Each sub-command lives in its own module under ``visnav.cli`` and provides two functions:

``add_parser(subparsers)``
    registers the sub-command's ``argparse`` parser;
``run(args) -> int``
    does the work and returns the exit status.

A user's mistake raised as ``ValueError`` / ``FileNotFoundError`` becomes one line on
stderr and exit status 1; no traceback reaches the terminal.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Sub-command modules, in the order ``visnav --help`` lists them.
COMMANDS = [
    "reproduce",
    "bench",
    "match",
    "detect",
    "odometry",
    "plan",
    "synth",
    "sweep",
]


class CommandError(Exception):
    """An error whose message is shown as-is, with the given exit status."""

    def __init__(self, message: str, status: int = 1):
        super().__init__(message)
        self.status = status


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="visnav",
        description="Color-invariant visual navigation: experiments, tools and benchmarks.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"visnav.cli.{name}")
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = args._run(args)
    except CommandError as exc:
        print(f"visnav {args.command}: {exc}", file=sys.stderr)
        return exc.status
    except (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError) as exc:
        print(f"visnav {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"visnav {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
