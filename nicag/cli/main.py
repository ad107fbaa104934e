"""Entry point of the `nicag` command: subcommands register themselves here."""

from __future__ import annotations

import argparse
import sys

from nicag.errors import NicagError


def build_parser() -> argparse.ArgumentParser:
    from nicag.cli import data, hands, model, objects, plugins, sim

    parser = argparse.ArgumentParser(prog="nicag", description="Continual learning of anthropomorphic grasping.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (hands, objects, data, model, sim, plugins):
        module.add_parser(sub)
    return parser


def _version() -> str:
    from nicag import __version__

    return f"nicag {__version__}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except NicagError as exc:
        print(f"nicag: error: {exc}", file=sys.stderr)
        return 1
    except (FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        print(f"nicag: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("nicag: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
