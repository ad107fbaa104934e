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


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


@pytest.mark.parametrize("page", RUNNABLE_PAGES, ids=lambda p: p.name)
def test_tutorial_code_runs(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    namespace: dict = {"__name__": "__tutorial__"}
    blocks = python_blocks(page)
    assert blocks, f"{page.name} has no python code"
    for k, block in enumerate(blocks):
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
