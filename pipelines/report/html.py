"""Static HTML of the report: sections of tables and images with relative paths."""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass, field

__all__ = ["Section", "table", "render"]

_CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
h1{margin-bottom:0}h2{border-bottom:1px solid #ccc;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ddd;padding:3px 8px;
font-size:13px;text-align:left}th{background:#f4f4f4}img{max-width:100%;margin:.3em 0}
.muted{color:#777}
"""


@dataclass
class Section:
    """A titled block: paragraphs (already-escaped HTML), tables and image paths."""

    title: str
    anchor: str
    parts: list[str] = field(default_factory=list)

    def text(self, s: str) -> None:
        self.parts.append(f"<p>{html.escape(s)}</p>")

    def html(self, s: str) -> None:
        self.parts.append(s)

    def image(self, rel: str, alt: str) -> None:
        self.parts.append(f'<img src="{html.escape(rel)}" alt="{html.escape(alt)}">')


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """An HTML table of escaped cells (floats with 3 significant digits)."""

    def cell(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.3g}"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def render(title: str, subtitle: str, sections: Sequence[Section]) -> str:
    """The whole page."""
    toc = "".join(f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in sections)
    body = "".join(
        f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>{"".join(s.parts)}</section>'
        for s in sections
    )
    return (
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"
        f'<h1>{html.escape(title)}</h1><p class="muted">{html.escape(subtitle)}</p>'
        f"<ul>{toc}</ul>{body}</body></html>\n"
    )
