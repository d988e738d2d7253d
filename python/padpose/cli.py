"""The ``padpose`` command: one entry point, one subcommand per ``padpose.cmd_*`` module.

Each ``padpose/cmd_<name>.py`` defines ``register(subparsers)``, which adds its parser and sets
``func`` (called with the parsed arguments, returning the exit code).

Exit codes, the same for every command (README, "Bad input and exit codes"):

* 0: done; the results are on stdout ("no pad in this image" is a result);
* 1: the work failed for a reason that is not the input's (a live source that stops delivering);
* 2: bad input: a bad argument, an unreadable or malformed file (image, camera, pad, config, model),
  a value the core refuses; one line ``padpose COMMAND: reason`` on stderr. A command given several
  images reports each one that cannot be used on its own line and goes on with the rest;
* 130: interrupted (Ctrl-C); 141: stdout was closed early (``| head``), quietly, as a shell tool killed by SIGPIPE.
"""
from __future__ import annotations

import argparse
import errno
import importlib
import io
import math
import os
import pkgutil
import sys

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141


class UsageError(Exception):
    """Bad input from the user: reported as one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with its errors on one line (``padpose estimate: --bbox: expected one argument (see
    padpose estimate --help)``), exit code 2, instead of the usage block and the error."""

    def error(self, message):
        one = " ".join(str(message).split())
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {one} (see {self.prog} --help)\n")


def bounded(kind, lo=None, hi=None, lo_open=False):
    """An argparse ``type=`` for a number within [lo, hi] (``lo_open``: above lo): finite, of ``kind``
    (int or float), else a one-line error naming the range. Every option that sizes time or memory uses one."""
    def parse(text):
        try:
            v = kind(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected {'a whole number' if kind is int else 'a number'}, got {text!r}") from None
        if kind is float and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            parts = ([f"{'above' if lo_open else 'at least'} {lo:g}"] if lo is not None else []) + \
                    ([f"at most {hi:g}"] if hi is not None else [])
            raise argparse.ArgumentTypeError(f"must be {' and '.join(parts)}, got {text}")
        return v
    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def _commands():
    import padpose

    names = sorted(m.name for m in pkgutil.iter_modules(padpose.__path__) if m.name.startswith("cmd_"))
    return [importlib.import_module(f"padpose.{n}") for n in names]


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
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


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _native_stderr_to_null() -> None:
    """For a program run: the native libraries' own messages on file descriptor 2 (libjpeg's "Premature end
    of JPEG file", libpng's "Read Error", GStreamer's and onnxruntime's logs) go to /dev/null, while Python's
    sys.stderr keeps the real stderr, so bad input gives one line, padpose's own. PADPOSE_NATIVE_STDERR=1
    keeps them."""
    if os.environ.get("PADPOSE_NATIVE_STDERR"):
        return
    try:
        sys.stderr.flush()
        keep = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
        sys.stderr = io.TextIOWrapper(io.FileIO(keep, "w"), encoding=getattr(sys.stderr, "encoding", None) or "utf-8",
                                      errors="backslashreplace", line_buffering=True, write_through=True)
    except (OSError, ValueError, AttributeError):  # no real stderr (embedded): leave it
        pass


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        _native_stderr_to_null()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line argument error
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    if not getattr(args, "func", None):
        parser.print_help()
        print("padpose: no command given (see padpose --help)", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"padpose {args.command}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        return _broken_pipe()
    except ValueError as exc:  # the core's std::invalid_argument: a value it refuses is bad input
        print(f"padpose {args.command}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        if exc.errno == errno.EPIPE:
            return _broken_pipe()
        bad_path = exc.errno in (errno.ENOENT, errno.EACCES, errno.EISDIR, errno.ENOTDIR, errno.EROFS, errno.ENAMETOOLONG)
        print(f"padpose {args.command}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT if bad_path else EXIT_FAILED
    except KeyboardInterrupt:
        print(f"padpose {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _broken_pipe() -> int:
    """stdout's reader went away (``| head``): no traceback, and no second error when Python flushes stdout at exit."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout replaced by something without a descriptor (tests)
        pass
    return EXIT_BROKEN_PIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
