"""Equations drawn as MathML when the site is built, so that every page shows them offline.

pymdownx.arithmatex (generic mode) leaves inline math as \\( \\) and display math as \\[ \\]
in elements of class "arithmatex". The notebook pages (mkdocs-jupyter) keep the notebooks'
$ $ and $$ $$ in their rendered Markdown cells ("jp-RenderedMarkdown") and in the table of
contents ("md-ellipsis"). This hook replaces each formula inside such an element by the
MathML that latex2mathml writes for it. Browsers draw MathML themselves: no script, no
network. A formula latex2mathml cannot read fails the build, naming the page and the formula.
"""

from __future__ import annotations

import html
import re

from latex2mathml.converter import convert
from mkdocs.exceptions import PluginError

MATH_CLASSES = frozenset({"arithmatex", "jp-RenderedMarkdown", "md-ellipsis"})

# A page as comments, elements whose text is not prose (taken whole), tags and text.
TOKEN = re.compile(r"<!--.*?-->|<(script|style|pre|code|textarea)\b.*?</\1\s*>|<[^>]*>|[^<]+",
                   re.S | re.I)
TAG = re.compile(r"<(/?)([A-Za-z][\w-]*)([^>]*)>", re.S)
CLASSES = re.compile(r"""\bclass\s*=\s*(?:"([^"]*)"|'([^']*)')""")
VOID = frozenset({"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
                  "source", "track", "wbr"})
# Display math first, so that $$ is never read as two empty inline formulas.
FORMULA = re.compile(r"\\\[(?P<d1>.+?)\\\]|\$\$(?P<d2>.+?)\$\$"
                     r"|\\\((?P<i1>.+?)\\\)|\$(?P<i2>[^$\s](?:[^$]*?[^$\s])?)\$", re.S)
UNKNOWN_COMMAND = re.compile(r">[^<]*?(\\[A-Za-z]+)[^<]*<")


def to_mathml(text: str) -> str:
    """`text` (HTML-escaped prose) with each formula in it replaced by its MathML."""

    def one(match: re.Match) -> str:
        display = match["d1"] is not None or match["d2"] is not None
        latex = html.unescape(next(g for g in match.groups() if g is not None))
        try:
            drawn = convert(latex, display="block" if display else "inline")
        except Exception as error:  # latex2mathml raises several types; all mean "unreadable"
            raise ValueError(f"cannot draw the formula {latex!r} as MathML: {error}") from error
        # latex2mathml passes unknown commands through as text and closes open groups itself.
        unknown = UNKNOWN_COMMAND.search(drawn)
        braces = re.sub(r"\\[{}]", "", latex)
        if unknown or braces.count("{") != braces.count("}"):
            why = f"unknown command {unknown[1]}" if unknown else "unbalanced braces"
            raise ValueError(f"cannot draw the formula {latex!r} as MathML: {why}")
        return drawn

    return FORMULA.sub(one, text)


def render_math(page_html: str) -> str:
    """The page with the formulas of its math elements (MATH_CLASSES) drawn as MathML."""
    parts, open_tags = [], []  # open_tags: (tag name, inside a math element)
    for token in TOKEN.finditer(page_html):
        piece = token.group(0)
        tag = TAG.fullmatch(piece) if piece.startswith("<") and token.group(1) is None else None
        inside = bool(open_tags) and open_tags[-1][1]
        if tag and tag[1]:
            name = tag[2].lower()
            while open_tags and open_tags.pop()[0] != name:
                pass
        elif tag:
            name = tag[2].lower()
            if name not in VOID and not tag[3].rstrip().endswith("/"):
                found = CLASSES.search(tag[3])
                classes = set((found[1] or found[2] or "").split()) if found else set()
                open_tags.append((name, inside or bool(classes & MATH_CLASSES)))
        elif inside and not piece.startswith("<"):
            piece = to_mathml(piece)
        parts.append(piece)
    return "".join(parts)


def on_post_page(output: str, page, config) -> str:
    """mkdocs' hook: every page leaves the build with its math as MathML."""
    try:
        return render_math(output)
    except ValueError as error:
        raise PluginError(f"{page.file.src_path}: {error}") from error
