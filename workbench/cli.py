"""Command line: ``workbench serve | fit | reproduce | select | execute | replay | sessions | demos
| import``.

Each sub-command lives in ``workbench/commands/<group>.py`` with ``register(subparsers)``, which adds
its parsers and sets ``func`` (called with the parsed ``argparse.Namespace``, returns an exit code).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from workbench import __version__


def build_parser() -> argparse.ArgumentParser:
    from workbench.commands import execute, importing, model, recording, reproduce, serve
    from workbench.commands import select as select_command

    parser = argparse.ArgumentParser(
        prog="workbench",
        description="TP-GMM with partially observable task frames: fit, reproduce, execute, serve, replay.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    serve.register(subparsers)
    model.register(subparsers)
    reproduce.register(subparsers)
    select_command.register(subparsers)
    execute.register(subparsers)
    recording.register(subparsers)
    importing.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as error:
        print(f"workbench {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
