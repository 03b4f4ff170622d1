"""The ``wildcam`` command line: thin, it only parses arguments and prints.

Each sub-command lives in its own module here with ``add_parser(subparsers)``; the work is
done by the library. Errors are one line on stderr and a non-zero exit code, never a
traceback: 1 when some inputs failed, 2 for bad usage or a failure before any input.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from .. import __version__
from ..io import ImageLoadError
from .common import EXIT_USAGE, fail

__all__ = ["main", "build_parser"]

#: sub-command modules of this package, each named like its command
COMMANDS = ("calibrate", "restore", "pose", "pointcloud", "train")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wildcam",
        description="Camera intrinsics (fx, fy, cx, cy) from one ordinary photo.",
    )
    parser.add_argument("--version", action="version", version=f"wildcam {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMANDS:
        try:
            module = importlib.import_module(f".{module_name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.startswith(__name__):
                continue  # command not built yet
            raise
        module.add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wildcam`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return fail("interrupted", code=130)
    except BrokenPipeError:
        return 0
    except ImageLoadError as exc:  # its message names the file and what is wrong with it
        return fail(str(exc))
    except Exception as exc:  # noqa: BLE001 - the CLI promises one line, never a traceback
        return fail(f"{type(exc).__name__}: {exc}" if not str(exc).startswith(type(exc).__name__) else str(exc))


if __name__ == "__main__":
    sys.exit(main())
