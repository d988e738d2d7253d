"""The ``padpose`` command: one entry point, one subcommand per ``padpose.cmd_*`` module.

Each ``padpose/cmd_<name>.py`` defines ``register(subparsers)``, which adds its parser and sets
``func`` (called with the parsed arguments, returning the exit code). Bad input exits with code 2
and a one-line reason on stderr.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys


class UsageError(Exception):
    """Bad input from the user: reported as one line, exit code 2."""


def _commands():
    import padpose

    names = sorted(m.name for m in pkgutil.iter_modules(padpose.__path__) if m.name.startswith("cmd_"))
    return [importlib.import_module(f"padpose.{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="padpose",
        description="Vision for precision landing: find the pad, measure the camera's pose, tell the autopilot.",
        epilog="Example: padpose estimate frame.jpg --camera rpi_v2_640x480 --pad paper --bbox 250,180,140,110 --json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from padpose import __version__

    parser.add_argument("--version", action="version", version=f"padpose {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _commands():
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"padpose {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"padpose {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
