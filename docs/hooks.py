"""MkDocs hooks (mkdocs.yml, ``hooks``): doctest examples in docstrings render as code, and
the command line's reference is the parser's own help.

Doctests.
The docstrings carry doctests (``>>> ...`` and their output) in prose, outside a numpydoc
*Examples* section, where Markdown would read them as text: an output such as
``['saddle']`` then looks like a reference link, which autorefs cannot resolve (a warning,
so ``--strict`` fails). This wraps every doctest block that starts a line (outside fenced
and indented code) in a ``pycon`` fence, for the pages and the docstrings alike
(mkdocstrings renders docstrings with the site's Markdown extensions).

The CLI reference. ``<!-- qh-sandbox help: NAME -->`` in a page becomes ``qh-sandbox NAME
--help`` (from :func:`app.cli.main.build_parser`, 88 columns) in a text block, and
``<!-- qh-sandbox help: the others -->`` the help of every subcommand the page has not
shown yet, each under its own heading: a subcommand added to the parser is in the
reference at once, and no option is described in two places.
"""

from __future__ import annotations

import argparse
import os
import re
from typing import Any

from markdown import Extension, Markdown
from markdown.preprocessors import Preprocessor
from mkdocs.plugins import event_priority

_FENCE = re.compile(r"^\s*(```|~~~)")


class _DoctestFences(Preprocessor):
    def run(self, lines: list[str]) -> list[str]:
        out: list[str] = []
        in_fence = in_doctest = False
        for line in lines:
            if in_doctest and (not line.strip() or _FENCE.match(line)):
                out.append("```")
                in_doctest = False
            if not in_doctest and _FENCE.match(line):
                in_fence = not in_fence
            elif not in_fence and not in_doctest and line.startswith(">>> "):
                if out and out[-1].strip():
                    out.append("")  # a fence must not continue a paragraph
                out.append("```pycon")
                in_doctest = True
            out.append(line)
        if in_doctest:
            out.append("```")
        return out


class DoctestFences(Extension):
    def extendMarkdown(self, md: Markdown) -> None:  # (Markdown's name for it)
        # before the fenced-code preprocessor (priority 25) turns the fences into code
        md.preprocessors.register(_DoctestFences(md), "doctest_fences", 30)


@event_priority(100)  # before mkdocstrings reads the extension list (its on_config)
def on_config(config: Any) -> Any:
    config.markdown_extensions.append(DoctestFences())
    return config


_HELP = re.compile(r"^<!-- qh-sandbox help: ([\w -]+) -->$", re.M)


def _subcommand_help() -> dict[str, str]:
    from app.cli.main import build_parser

    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "88"  # argparse wraps to the terminal's width
    try:
        (sub,) = (a for a in build_parser()._actions
                  if isinstance(a, argparse._SubParsersAction))
        return {name: p.format_help() for name, p in sub.choices.items()}
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    if not _HELP.search(markdown):
        return markdown
    helps = _subcommand_help()
    shown = set(_HELP.findall(markdown)) - {"the others"}
    unknown = shown - set(helps)
    if unknown:
        raise ValueError(f"no such qh-sandbox subcommand: {sorted(unknown)}")

    def block(name: str) -> str:
        return f"```text\n{helps[name].rstrip()}\n```"

    def replace(m: re.Match[str]) -> str:
        if m.group(1) != "the others":
            return block(m.group(1))
        return "\n\n".join(f"## {name}\n\n{block(name)}" for name in helps
                             if name not in shown)

    return _HELP.sub(replace, markdown)
