"""The documentation site: `mkdocs build --strict` passes offline, every page under docs/
is in the nav and in the built site, the benchmark page shows benchmarks/README.md, and
the import rules that docs/layers.md states hold in the source."""

from __future__ import annotations

import ast
import html
import importlib.util
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p.relative_to(DOCS).as_posix() for p in [*DOCS.glob("*.md"), *DOCS.glob("tutorials/*.md")])


def _config() -> dict:
    return yaml.safe_load((ROOT / "mkdocs.yml").read_text())


def _nav_pages(node) -> list[str]:
    """Every page the nav names, in order (nested sections included)."""
    if isinstance(node, str):
        return [node]
    if isinstance(node, list):
        return [page for item in node for page in _nav_pages(item)]
    if isinstance(node, dict):
        return [page for value in node.values() for page in _nav_pages(value)]
    return []


def _built_path(site: Path, page: str, directory_urls: bool) -> Path:
    stem = page[: -len(".md")]
    if not directory_urls or stem == "index" or stem.endswith("/index"):
        return site / f"{stem}.html"
    return site / stem / "index.html"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                           str(ROOT / "mkdocs.yml"), "--site-dir", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"mkdocs build --strict failed:\n{done.stdout}\n{done.stderr}"
    return out


def test_config_is_the_documented_one():
    config = _config()
    assert config["site_name"] == "nicag"
    assert config["docs_dir"] == "docs"
    assert config.get("theme", {}).get("name") == "mkdocs"
    assert not config.get("plugins"), "the site builds offline with the built-in search and no other plugin"
    for hook in config.get("hooks", []):
        assert (ROOT / hook).is_file(), f"hook {hook} is not a file of this repository"


def test_nav_names_every_page_once():
    nav = _nav_pages(_config()["nav"])
    assert len(nav) == len(set(nav)), f"pages named twice in the nav: {sorted({p for p in nav if nav.count(p) > 1})}"
    missing = sorted(set(PAGES) - set(nav))
    assert not missing, f"pages not in mkdocs.yml's nav: {missing}"
    unknown = sorted(set(nav) - set(PAGES))
    assert not unknown, f"the nav names pages that are not under docs/: {unknown}"


def test_nav_has_the_named_sections():
    titles = {}

    def walk(node):
        if isinstance(node, list):
            for item in node:
                walk(item)
        elif isinstance(node, dict):
            for title, value in node.items():
                titles[title] = value
                walk(value)

    walk(_config()["nav"])
    assert titles["Getting started"] == "getting_started.md"
    assert titles["The three layers"] == "layers.md"
    assert titles["CLI reference"] == "cli.md"
    assert titles["Data format"] == "data.md"
    assert titles["Paper-to-code map"] == "paper_map.md"
    assert titles["Benchmark results"] == "benchmarks.md"
    assert sorted(_nav_pages(titles["Tutorials"])) == [p for p in PAGES if p.startswith("tutorials/")]


def test_every_page_is_built(site):
    directory_urls = _config().get("use_directory_urls", True)
    missing = [page for page in PAGES if not _built_path(site, page, directory_urls).is_file()]
    assert not missing, f"no built page for {missing}"


def test_the_site_loads_nothing_from_the_network(site):
    remote = re.compile(r"<(?:script|link|img)\b[^>]*\b(?:src|href)=\"(?:https?:)?//[^\"]*\"", re.I)
    found = {path.relative_to(site).as_posix(): remote.findall(path.read_text())
             for path in site.rglob("*.html")}
    found = {page: hits for page, hits in found.items() if hits}
    assert not found, f"pages that fetch from the network: {found}"


def test_every_picture_of_the_site_is_in_it(site):
    broken = []
    for path in site.rglob("*.html"):
        for src in re.findall(r"<img\b[^>]*\bsrc=\"([^\"]+)\"", path.read_text()):
            if not (path.parent / html.unescape(src)).is_file():
                broken.append(f"{path.relative_to(site).as_posix()}: {src}")
    assert not broken, f"pictures that are not in the site: {broken}"


def _text(fragment: str) -> str:
    return " ".join(html.unescape(re.sub(r"<[^>]+>", "", fragment)).split())


def test_the_benchmark_page_shows_benchmarks_readme(site):
    readme = (ROOT / "benchmarks" / "README.md").read_text()
    assert "`benchmarks/README.md`" in (DOCS / "benchmarks.md").read_text(), "docs/benchmarks.md names its file"
    page = _built_path(site, "benchmarks.md", _config().get("use_directory_urls", True)).read_text()
    built = [_text(re.sub(r"<a class=\"headerlink\".*?</a>", "", h)) for h in re.findall(r"<h[23][^>]*>(.*?)</h[23]>", page, re.S)]
    sections = [" ".join(line.lstrip("#").replace("`", "").split()) for line in readme.splitlines()
                if re.match(r"#{2,3} ", line)]
    assert sections, "benchmarks/README.md has no sections"
    missing = [s for s in sections if s not in built]
    assert not missing, f"sections of benchmarks/README.md missing from the site's benchmark page: {missing}"
    assert "the site shows benchmarks/README.md here" not in page


def test_escaped_pipes_in_table_code_read_as_on_github(site):
    spec = importlib.util.spec_from_file_location("nicag_docs_tables_hook", ROOT / "docs_hooks" / "tables.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    unescape_table_pipes = hook.unescape_table_pipes
    text = "| `a \\| b` | c \\| d |\n```\n| `e \\| f` |\n```\nplain `g \\| h`"
    assert unescape_table_pipes(text) == "| `a | b` | c \\| d |\n```\n| `e \\| f` |\n```\nplain `g \\| h`"
    escaped = {path.relative_to(site).as_posix() for path in site.rglob("*.html")
               if re.search(r"<code>[^<]*\\\|", path.read_text())}
    assert not escaped, f"code with a backslash before a pipe: {sorted(escaped)}"


def test_getting_started_has_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    page = (DOCS / "getting_started.md").read_text()
    commands = re.findall(r"```bash\n(.*?)\n```", readme, re.S)
    test_commands = [c for c in commands if "python -m pytest" in c]
    assert test_commands, "README.md has no test command"
    for command in test_commands:
        assert command in page, f"docs/getting_started.md lacks the README's command {command!r}"
    assert "nicag run" in page


# The import rules of docs/layers.md, checked on the source (every import statement,
# those inside functions too).

FOUNDATION_EXEMPT = {"nicag"}
DATA = {"nicag.objects", "nicag.data"}
ALGORITHM = {"nicag.cl", "nicag_plugins", "nicag.model", "nicag.losses", "nicag.metrics", "nicag.train"}
JUDGES = {"nicag.sim", "nicag.contact", "nicag.evaluate"}
LOOP = {"nicag.run"}
CLI = {"nicag.cli"}


def _module(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[0] == "plugins":
        parts[0] = "nicag_plugins"
    package = parts[-1] == "__init__"
    if package:
        parts = parts[:-1]
    return ".".join(parts), package


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[0] if parts[0] != "nicag" or len(parts) == 1 else f"nicag.{parts[1]}"


def _imports() -> dict[str, set[str]]:
    """{top-level part (nicag.data, nicag_plugins, ...): the other parts its modules import}."""
    graph: dict[str, set[str]] = defaultdict(set)
    for path in sorted([*ROOT.glob("nicag/**/*.py"), *ROOT.glob("plugins/*.py")]):
        name, package = _module(path)
        here = name.split(".") if package else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[: len(here) - (node.level - 1)] + ([node.module] if node.module else []))
                targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
            else:
                continue
            for target in targets:
                if target.split(".")[0] in ("nicag", "nicag_plugins") and _top(target) != _top(name):
                    graph[_top(name)].add(_top(target))
    return graph


@pytest.mark.parametrize("layer, forbidden", [
    (DATA, ALGORITHM | {"nicag.evaluate"} | LOOP | CLI),
    (JUDGES, DATA - {"nicag.objects"} | ALGORITHM | LOOP | CLI),
    (ALGORITHM, {"nicag.sim", "nicag.contact"} | LOOP | CLI),
], ids=["data", "judges", "algorithm"])
def test_imports_go_one_way(layer, forbidden):
    graph = _imports()
    assert graph["nicag.cl"] & DATA and graph["nicag.model"] & DATA, "the import graph misses known imports"
    wrong = {part: sorted(graph[part] & forbidden) for part in sorted(layer) if graph[part] & forbidden}
    assert not wrong, f"imports against the rules of docs/layers.md: {wrong}"


def test_only_the_command_line_and_the_package_import_the_loop():
    graph = _imports()
    importers = sorted(part for part, targets in graph.items() if "nicag.run" in targets)
    assert set(importers) <= {"nicag", "nicag.cli"}, f"nicag.run imported by {importers}"
