"""The HTML page machinery the reports share (``cosim report``'s index.html, ``cosim identify``'s report.html):
one self-contained page with Plotly's JavaScript embedded once (no network), plain tables, one style.

It sits below every package that writes a page (identify under master, analysis above it), so both use one.
Every text from data is escaped here or by the caller; Plotly escapes its own JSON.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import Any

STYLE = ("body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;color:#222}"
         "table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;"
         "text-align:right}th{background:#f3f3f3}td:first-child,td:nth-child(2){text-align:left}"
         "pre{background:#f7f7f7;padding:.6em;overflow-x:auto}")


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """An HTML table; floats with two decimals (non-finite: —), everything else escaped as text."""
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.2f}" if math.isfinite(v) else "—"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def figure_div(fig: Any, div_id: str) -> str:
    """A Plotly figure as a div for :func:`page` (which embeds Plotly's JavaScript once)."""
    return str(fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config={"displaylogo": False}))


def page(title: str, parts: Sequence[str], style: str = "") -> str:
    """The whole page: ``parts`` (HTML, already escaped) after Plotly's JavaScript, embedded once."""
    import plotly.offline

    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{STYLE}{style}</style><script type='text/javascript'>{plotly.offline.get_plotlyjs()}</script>"
            "</head><body>" + "\n".join(parts) + "</body></html>")
