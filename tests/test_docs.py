"""The docs: tutorials run as written, and every public name and CLI command is documented."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

import nicag

DOCS = Path(__file__).resolve().parents[1] / "docs"
TUTORIALS = sorted(DOCS.glob("tutorials/*.md"))
RUNNABLE_PAGES = TUTORIALS + [p for p in sorted(DOCS.glob("*.md")) if "<!-- runs in the tests -->" in p.read_text()]


def code_blocks(path: Path) -> list[tuple[str, str]]:
    """(language, code) of the python and bash blocks, in page order."""
    return re.findall(r"```(python|bash)\n(.*?)```", path.read_text(), flags=re.S)


def run_shell(block: str, cwd: Path, name: str) -> None:
    import os
    import subprocess
    import sys

    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    done = subprocess.run(["bash", "-e", "-c", block], cwd=cwd, env=env, capture_output=True, text=True)
    assert done.returncode == 0, f"{name} failed:\n{block}\n{done.stdout}\n{done.stderr}"


@pytest.mark.parametrize("page", RUNNABLE_PAGES, ids=lambda p: p.name)
def test_tutorial_code_runs(page, tmp_path, monkeypatch):
    """A tutorial runs top to bottom as written, its shell commands too; other pages run
    their python blocks."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    namespace: dict = {"__name__": "__tutorial__"}
    blocks = [(lang, code) for lang, code in code_blocks(page) if lang == "python" or page in TUTORIALS]
    assert any(lang == "python" for lang, _ in blocks), f"{page.name} has no python code"
    for k, (lang, block) in enumerate(blocks):
        if lang == "bash":
            run_shell(block, tmp_path, f"{page.name}[block {k}]")
            continue
        try:
            exec(compile(block, f"{page.name}[block {k}]", "exec"), namespace)
        finally:
            nicag.plugins.refresh()


def _public_names() -> list[tuple[str, str]]:
    names = []
    for module_info in pkgutil.walk_packages(nicag.__path__, "nicag."):
        if ".cli" in module_info.name or any(part.startswith("_") for part in module_info.name.split(".")):
            continue
        module = importlib.import_module(module_info.name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                names.append((module.__name__, name))
    return names


def test_every_public_function_and_class_is_documented():
    text = "\n".join(p.read_text() for p in DOCS.rglob("*.md"))
    missing = [f"{module}.{name}" for module, name in _public_names() if not re.search(rf"\b{name}\b", text)]
    assert not missing, f"not mentioned in docs/: {missing}"


def _cli_commands() -> list[str]:
    from nicag.cli.main import build_parser

    commands = []

    def walk(parser, prefix):
        subs = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not subs:
            commands.append(prefix)
        for action in subs:
            for name, child in action.choices.items():
                walk(child, f"{prefix} {name}")

    walk(build_parser(), "nicag")
    return commands


def test_every_cli_command_is_documented():
    text = (DOCS / "cli.md").read_text()
    missing = [c for c in _cli_commands() if c not in text]
    assert not missing, f"not in docs/cli.md: {missing}"


def _leaf_parsers() -> dict:
    from nicag.cli.main import build_parser

    leaves = {}

    def walk(parser, prefix):
        subs = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not subs:
            leaves[prefix] = parser
        for action in subs:
            for name, child in action.choices.items():
                walk(child, f"{prefix} {name}")

    walk(build_parser(), "nicag")
    return leaves


def _options(parser) -> set[str]:
    return {max(a.option_strings, key=len) for a in parser._actions if a.option_strings and a.dest != "help"}


def _documented_options(command: str) -> set[str] | None:
    """The options in the synopsis of `command`'s row of docs/cli.md (None: no row)."""
    for line in (DOCS / "cli.md").read_text().splitlines():
        match = re.match(r"\|\s*`([^`]*)`", line)
        if match and re.match(rf"{re.escape(command)}(\s|$)", match.group(1)):
            return set(re.findall(r"(?<![\w-])(--?[a-zA-Z][\w-]*)", match.group(1)))
    return None


@pytest.mark.parametrize("command", sorted(_leaf_parsers()))
def test_every_option_of_every_command_is_in_its_row_of_cli_md(command):
    documented = _documented_options(command)
    assert documented is not None, f"docs/cli.md has no row for {command}"
    options = _options(_leaf_parsers()[command])
    assert documented == options, (f"{command}: missing from docs/cli.md {sorted(options - documented)}, "
                                   f"documented but not an option {sorted(documented - options)}")


@pytest.mark.parametrize("command", sorted(_leaf_parsers()))
def test_every_option_has_help_and_shows_its_default(command):
    import argparse

    for action in _leaf_parsers()[command]._actions:
        if action.dest == "help":
            continue
        name = max(action.option_strings, key=len) if action.option_strings else action.dest
        assert action.help, f"{command} {name} has no help text"
        if action.default not in (None, False, argparse.SUPPRESS) and action.option_strings:
            assert "default" in action.help, f"{command} {name}: help does not show its default {action.default!r}"


def test_defaults_taken_from_presets_are_the_presets():
    from nicag.data.make import PRESETS
    from nicag.train import TRAIN_PRESETS

    leaves = _leaf_parsers()
    helps = {c: {max(a.option_strings, key=len): a.help for a in p._actions if a.option_strings}
             for c, p in leaves.items()}
    assert ", ".join(f"{n} {p.epochs}" for n, p in TRAIN_PRESETS.items()) in helps["nicag train"]["--epochs"]
    for option, field in (("--objects-limit", "objects_limit"), ("--grasps", "grasps"), ("--min-grasps", "min_grasps")):
        assert ", ".join(f"{n} {getattr(p, field)}" for n, p in PRESETS.items()) in helps["nicag data make"][option]
