r"""Text from scene files and users, made safe for viser's markdown panel.

viser renders markdown with raw HTML enabled and unsanitised (``rehypeRawDom``): a scene
description holding ``<iframe srcdoc=...>``, ``<img src=//host>``, ``<style>`` or ``<meta
http-equiv=refresh>`` would act in every tab that shows it. Everything shown in the panel
that comes from a file or a user (descriptions, names, keys, file names, messages) goes
through :func:`untrusted_markdown` first:

* ``&`` and ``<`` are escaped, so no tag, comment, entity trick or ``<scheme:...>``
  autolink survives: the text shows literally (``<edit>`` reads ``<edit>``);
* images are turned into links (an image loads its URL by itself, a link only on a click):
  the ``!`` of ``![...]`` becomes an entity, which no backslash in front can undo,
* link destinations with a scheme other than http(s) and mailto become ``#``
  (``javascript:``, ``data:``, ``vbscript:``, also written ``data\:`` with an escape).

The markdown itself (emphasis, lists, code, tables, headings) renders as before.

>>> untrusted_markdown('**k_t** <img src=x onerror=alert(1)> & [x](javascript:alert(1))')
'**k_t** &lt;img src=x onerror=alert(1)> &amp; [x](#))'
>>> print(untrusted_markdown(r"![logo](https://e.example/p.png) \![x](y) [d](data\:x)"))
&#33;[logo](https://e.example/p.png) \&#33;[x](y) [d](#)
"""

from __future__ import annotations

import re

__all__ = ["plain_text", "untrusted_markdown"]

_SAFE_SCHEMES = ("http", "https", "mailto")

# [text](destination ...) and ![alt](destination ...): the destination runs to the first
# space or closing parenthesis (markdown allows no raw spaces in it).
_INLINE_LINK = re.compile(r"(\]\(\s*)([^)\s]*)")
# [label]: destination (a reference definition, at the start of a line)
_REFERENCE = re.compile(r"(?m)^(\s{0,3}\[[^\]]+\]:\s*)(\S+)")
_IMAGE = re.compile(r"!(?=\[)")


def _safe_destination(match: re.Match[str]) -> str:
    dest = match.group(2)
    # What the browser gets: markdown drops backslash escapes and decodes entities (ours:
    # the file's own '&' is escaped), browsers drop tabs, newlines and leading control
    # characters. Any colon before the first '/', '?' or '#' starts a scheme: only
    # http(s) and mailto pass ("data\:", "java&#92;script:" and the like become "#").
    probe = dest.replace("&#92;", "").replace("&#33;", "!").replace("\\", "")
    probe = re.sub(r"[\x00-\x20\x7f]", "", probe).lower()
    head = re.split(r"[/?#]", probe, maxsplit=1)[0]
    if ":" in head and head.split(":", 1)[0] not in _SAFE_SCHEMES:
        dest = "#"
    return match.group(1) + dest


def untrusted_markdown(text: str) -> str:
    """Markdown from a file or a user with raw HTML, images and unsafe links disarmed."""
    out = text.replace("&", "&amp;").replace("<", "&lt;")
    # '!' before '[' as an entity: no backslash in front (the file's own, say) can turn
    # it back into an image
    out = _IMAGE.sub("&#33;", out)
    out = _INLINE_LINK.sub(_safe_destination, out)
    return _REFERENCE.sub(_safe_destination, out)


def plain_text(text: str) -> str:
    """Text shown literally inside markdown (a file name, a key, an error message): HTML
    disarmed as above and markdown's own punctuation backslash-escaped.

    >>> print(plain_text("<file>: *bad* [x](y)"))
    &lt;file\\>: \\*bad\\* \\[x\\]\\(y\\)
    """
    out = text.replace("&", "&amp;").replace("<", "&lt;")
    return re.sub(r"([\\`*_{}\[\]()#+\-.!|~>])", r"\\\1", out)
