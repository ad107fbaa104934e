"""MkDocs hook: `\\|` inside a code span of a table row reads as `|`, as on GitHub.

GitHub's Markdown needs a pipe inside a table cell escaped, code spans included
(`` `a \\| b` ``), and shows it as a plain `|`. Python-Markdown already ignores pipes
inside code spans when it splits a row into cells, but keeps the backslash there. This
hook drops it, in table rows only, outside fenced code blocks, so each page reads the same
on GitHub and on the site.
"""

from __future__ import annotations

import re

CODE_SPAN = re.compile(r"(`+)(.+?)\1")


def unescape_table_pipes(markdown: str) -> str:
    lines = markdown.split("\n")
    fenced = False
    for k, line in enumerate(lines):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and line.lstrip().startswith("|"):
            lines[k] = CODE_SPAN.sub(lambda m: m.group(1) + m.group(2).replace("\\|", "|") + m.group(1), line)
    return "\n".join(lines)


def on_page_markdown(markdown: str, page, config, files) -> str:
    return unescape_table_pipes(markdown)
