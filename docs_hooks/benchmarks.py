"""MkDocs hook: the site's benchmark page shows `benchmarks/README.md` as it stands.

`docs/benchmarks.md` is a short page that says where the measured figures live and ends
with the marker line below; when the site is built, the marker is replaced by the text of
`benchmarks/README.md` (its own title dropped, the rest unchanged), so the figures are
written once, in the benchmarks folder, beside the scripts that measure them.

Links in `benchmarks/README.md` are relative to the benchmarks folder; those into
`../docs/` are rewritten to point inside the site, and its pictures (results under the
benchmarks folder) are copied into the site under `benchmarks/`. Any other relative
link would point outside the site, and `mkdocs build --strict` says so.
"""

from __future__ import annotations

import re
from pathlib import Path

PAGE = "benchmarks.md"
MARKER = "<!-- the site shows benchmarks/README.md here -->"
README = Path(__file__).resolve().parents[1] / "benchmarks" / "README.md"


def benchmark_text(readme: Path = README) -> str:
    """benchmarks/README.md without its first-level title, its links into docs/ made
    relative to the docs folder."""
    text = readme.read_text(encoding="utf-8")
    lines = text.splitlines()
    if lines and lines[0].startswith("# "):
        lines = lines[1:]
    body = "\n".join(lines).strip("\n") + "\n"
    body = re.sub(r"(\]\()\.\./docs/", r"\1", body)
    for picture in pictures(readme):
        body = body.replace(f"]({picture})", f"](benchmarks/{picture})")
    return body


def pictures(readme: Path = README) -> list[str]:
    """The pictures benchmarks/README.md shows from inside the benchmarks folder."""
    found = re.findall(r"!\[[^\]]*\]\(([^)\s:]+\.(?:png|jpg|jpeg|svg))\)", readme.read_text(encoding="utf-8"))
    return sorted({p for p in found if not p.startswith("../")})


def on_files(files, config):
    from mkdocs.structure.files import File

    for picture in pictures():
        files.append(File.generated(config, f"benchmarks/{picture}", abs_src_path=str(README.parent / picture)))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"docs/{PAGE} lost its marker line {MARKER!r}")
    return markdown.replace(MARKER, benchmark_text())


def on_serve(server, config, builder):
    """`mkdocs serve` rebuilds when benchmarks/README.md changes."""
    server.watch(str(README))
    return server
