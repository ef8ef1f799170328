"""A self-contained HTML run report: tables, the config, and every figure and animation
embedded as a base64 ``data:`` URI (no external file, script source or network request).

Every number cell carries ``data-key``, the path of its value in the run's ``summary.json``
(``tasks.0.success_rate``), so a reader (or a test) can check the page against the file. A
short inline script records each image's natural size on the page once it has loaded
(``data-natural-width`` / ``data-natural-height``; ``<body data-images-loaded="K">``).
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence

__all__ = ["format_value", "report_html", "table_html"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1200px;color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.8em}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f2f2f2}td.l,th.l,table.text td,table.text th{text-align:left}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.85em;color:#555}
pre{background:#f7f7f7;padding:.8em;overflow:auto;font-size:.8em}
"""

_SCRIPT = """
window.addEventListener('load', function () {
  var imgs = document.querySelectorAll('img');
  var ok = 0;
  imgs.forEach(function (im) {
    im.setAttribute('data-natural-width', im.naturalWidth);
    im.setAttribute('data-natural-height', im.naturalHeight);
    if (im.complete && im.naturalWidth > 0 && im.naturalHeight > 0) { ok += 1; }
  });
  document.body.setAttribute('data-images-loaded', ok);
  document.body.setAttribute('data-images', imgs.length);
});
"""


def format_value(v) -> str:
    """How a number is shown: 4 significant digits, ``true``/``false``, ``—`` for none."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def table_html(
    header: Sequence[str], rows: Sequence[Sequence], *, keys=None, text: bool = False
) -> str:
    """An HTML table; ``keys[r][c]`` (or ``None``) is the ``data-key`` of a cell, whose
    value is shown with :func:`format_value`. The first column is left-aligned (every
    column with ``text``)."""
    out = ['<table class="text"><tr>' if text else "<table><tr>"]
    out += [
        f'<th class="{"l" if i == 0 else ""}">{html.escape(h)}</th>' for i, h in enumerate(header)
    ]
    out.append("</tr>")
    for r, row in enumerate(rows):
        out.append("<tr>")
        for c, v in enumerate(row):
            key = keys[r][c] if keys is not None else None
            attr = f' data-key="{html.escape(key)}"' if key else ""
            cls = ' class="l"' if c == 0 else ""
            out.append(f"<td{cls}{attr}>{format_value(v)}</td>")
        out.append("</tr>")
    out.append("</table>")
    return "".join(out)


def _img(caption: str, mime: str, data: bytes) -> str:
    b64 = base64.b64encode(data).decode("ascii")
    cap = html.escape(caption)
    return (
        f'<figure><img alt="{cap}" src="data:{mime};base64,{b64}">'
        f"<figcaption>{cap}</figcaption></figure>"
    )


def report_html(
    *,
    title: str,
    intro: str = "",
    sections: Sequence[tuple[str, str]] = (),
    images: Sequence[tuple[str, str, bytes]] = (),
    config: dict | None = None,
) -> str:
    """The report page.

    Args:
      title: page heading.
      intro: a paragraph of plain text under it.
      sections: ``(heading, html)`` blocks (tables from :func:`table_html`), in order.
      images: ``(caption, mime type, bytes)`` figures and animations, embedded.
      config: shown as JSON.

    Returns:
      The HTML text.
    """
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>",
        f"<script>{_SCRIPT}</script></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    if intro:
        parts.append(f"<p>{html.escape(intro)}</p>")
    for heading, block in sections:
        parts.append(f"<h2>{html.escape(heading)}</h2>{block}")
    if images:
        parts.append("<h2>Figures and animations</h2>")
        parts += [_img(c, m, d) for c, m, d in images]
    if config is not None:
        parts.append("<h2>Config</h2><pre>")
        parts.append(html.escape(json.dumps(config, indent=2)))
        parts.append("</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)
