"""The report: ``report.md`` and a self-contained ``report.html``.

:func:`write_report` turns a list of sections into ``report.md`` (figures by relative path)
and ``report.html``: one file with the figures embedded as base64 data URIs, inline CSS and no
external reference. A tiny inline script records ``document.body.dataset.imagesOk = "N/M"``
after the load event; ``scripts/check_report.py`` reads it from a headless browser.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from ..io import atomic_path
from .markdown import _cell, _html_table, _inline, _md_table, _table_cells, markdown_to_html

__all__ = ["write_report"]


_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml"}
_CSS = """
body{font-family:Georgia,'DejaVu Serif',serif;color:#222;background:#fff;max-width:980px;
margin:2em auto;padding:0 1.5em;line-height:1.5}
h1{border-bottom:2px solid #333;padding-bottom:.2em}h2{border-bottom:1px solid #bbb;
margin-top:2em;padding-bottom:.1em}
nav ol{columns:2}figure{margin:1.5em 0;text-align:center}
figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.92em;color:#444;margin-top:.4em}
table{border-collapse:collapse;margin:1.2em auto;font-size:.92em}
caption{caption-side:top;font-weight:bold;padding:.3em}
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#eee}tbody tr:nth-child(even){background:#f7f7f7}
code{font-family:'DejaVu Sans Mono',Consolas,monospace;font-size:.9em;background:#f3f3f3;
padding:0 .2em}pre{background:#f3f3f3;padding:.8em;overflow-x:auto}pre code{padding:0}
table.provenance td:first-child{font-family:monospace;white-space:nowrap}
table.provenance td{word-break:break-all}
"""
_SCRIPT = """window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.dataset.imagesOk = ok + "/" + imgs.length;
});"""


def _data_uri(path: Path, where: str) -> str:
    if not path.is_file():
        raise FileNotFoundError(f"{where}: figure file {str(path)!r} does not exist")
    mime = _MIME.get(path.suffix.lower())
    if mime is None:
        raise ValueError(f"{where}: figure must be one of {sorted(_MIME)}, got {path.name!r}")
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def write_report(
    out_dir, title: str, sections: Sequence[Mapping], provenance: Mapping
) -> tuple[Path, Path]:
    """Write ``out_dir/report.md`` and a self-contained ``out_dir/report.html``.

    Parameters
    ----------
    out_dir : path-like
        Created if needed.
    title : str
        Report title.
    sections : sequence of dict
        ``{"title": str, "body": markdown str, "figures": [(path, caption)],
        "tables": [{"caption": str, "header": [...], "rows": [[...]]}]}``; only ``title``
        is required. Bodies use the subset of :func:`markdown_to_html`.
    provenance : mapping
        Rendered as a key / value table at the end (package version, git revision, seeds...).

    Returns
    -------
    (md_path, html_path) : tuple of Path
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [f"# {title}", ""]
    body = [f"<h1>{_inline(title)}</h1>"]
    toc = []
    n_fig = n_tab = 0
    for s_idx, sec in enumerate(sections):
        where = f"sections[{s_idx}]"
        if "title" not in sec:
            raise ValueError(f"{where} must have a 'title', got keys {sorted(sec)}")
        anchor = f"sec-{s_idx + 1}"
        toc.append(f'<li><a href="#{anchor}">{_inline(sec["title"])}</a></li>')
        md += [f"## {sec['title']}", ""]
        body.append(f'<section id="{anchor}"><h2>{_inline(sec["title"])}</h2>')
        text = sec.get("body", "") or ""
        if text.strip():
            md += [text.strip(), ""]
            body.append(markdown_to_html(text))
        for f_idx, (fig_path, caption) in enumerate(sec.get("figures", ()) or ()):
            fig_path = Path(fig_path)
            uri = _data_uri(fig_path, f"{where}['figures'][{f_idx}]")
            n_fig += 1
            rel = Path(os.path.relpath(fig_path.resolve(), out_dir.resolve())).as_posix()
            md += [f"![{caption}]({rel})", "", f"*Figure {n_fig}: {caption}*", ""]
            body.append(
                f'<figure><img src="{uri}" alt="{html.escape(caption, quote=True)}">'
                f"<figcaption><b>Figure {n_fig}.</b> {_inline(caption)}</figcaption></figure>"
            )
        for t_idx, table in enumerate(sec.get("tables", ()) or ()):
            header, rows = _table_cells(table, f"{where}['tables'][{t_idx}]")
            n_tab += 1
            caption = str(table.get("caption", ""))
            md += [f"**Table {n_tab}: {caption}**", "", _md_table(header, rows), ""]
            body.append(_html_table(header, rows, caption=f"Table {n_tab}. {caption}"))
        body.append("</section>")

    prov_rows = [[str(k), _cell(v)] for k, v in provenance.items()]
    md += ["## Provenance", "", _md_table(["key", "value"], prov_rows), ""]
    toc.append('<li><a href="#provenance">Provenance</a></li>')
    prov = _html_table(["key", "value"], prov_rows).replace("<table>", '<table class="provenance">')
    body.append(f'<section id="provenance"><h2>Provenance</h2>{prov}</section>')
    body.insert(1, f"<nav><ol>{''.join(toc)}</ol></nav>")

    page = (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style>"
        f"<script>{_SCRIPT}</script></head>\n<body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
    md_path = out_dir / "report.md"
    html_path = out_dir / "report.html"
    with atomic_path(md_path) as tmp:
        tmp.write_text("\n".join(md), encoding="utf-8")
    with atomic_path(html_path) as tmp:  # the report last: it marks a finished reproduction
        tmp.write_text(page, encoding="utf-8")
    return md_path, html_path
