"""Entry point of the `nicag` command: subcommands register themselves here."""

from __future__ import annotations

import argparse
import sys

from nicag.errors import NicagError


def build_parser() -> argparse.ArgumentParser:
    from nicag.cli import bench, data, hands, model, objects, plugins, run, sim

    parser = argparse.ArgumentParser(prog="nicag", description="Continual learning of anthropomorphic grasping.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in (run, hands, objects, data, model, sim, bench, plugins):
        module.add_parser(sub)
    return parser


def _version() -> str:
    from nicag import __version__

    return f"nicag {__version__}"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it stops as it does on Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Run one command; usage errors exit 2 (argparse), every other error 1, Ctrl-C 130
    and SIGTERM 143, each after committing what was finished."""
    import signal
    import threading

    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args.run(args) or 0)
    except NicagError as exc:
        print(f"nicag: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # output piped into `head` and the like
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # a missing file, an unwritable folder, a full disk
        print(f"nicag: error: {exc}", file=sys.stderr)
        return 1
    except Terminated:
        print("nicag: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("nicag: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
