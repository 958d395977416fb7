"""A small markdown subset rendered to HTML, and the tables of the report."""

from __future__ import annotations

import html
import json
import math
import re
from collections.abc import Mapping

import numpy as np

__all__ = ["markdown_to_html"]


_INLINE_CODE = re.compile(r"(`+)(.+?)\1")
_BOLD = re.compile(r"\*\*(?=\S)(.+?)(?<=\S)\*\*|(?<!\w)__(?=\S)(.+?)(?<=\S)__(?!\w)")
_ITALIC = re.compile(r"(?<![*\w])\*(?=\S)(.+?)(?<=\S)\*(?!\*)|(?<!\w)_(?=\S)(.+?)(?<=\S)_(?!\w)")
_BULLET = re.compile(r"^\s{0,3}([-*+]|\d+[.)])\s+(.*)$")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_TABLE_SEP = re.compile(r"^\s*\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?\s*$")


def _inline(text: str) -> str:
    """Escape HTML, then render `code`, **bold** and *italic* (code spans kept verbatim)."""
    out = []
    pos = 0
    for m in _INLINE_CODE.finditer(text):
        out.append(_emphasis(html.escape(text[pos : m.start()], quote=False)))
        out.append(f"<code>{html.escape(m.group(2).strip(), quote=False)}</code>")
        pos = m.end()
    out.append(_emphasis(html.escape(text[pos:], quote=False)))
    return "".join(out)


def _emphasis(s: str) -> str:
    s = _BOLD.sub(lambda m: f"<strong>{m.group(1) or m.group(2)}</strong>", s)
    return _ITALIC.sub(lambda m: f"<em>{m.group(1) or m.group(2)}</em>", s)


def _split_row(line: str) -> list[str]:
    line = line.strip()
    line = line[1:] if line.startswith("|") else line
    line = line[:-1] if line.endswith("|") and not line.endswith("\\|") else line
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line)]


def markdown_to_html(text: str, *, min_heading: int = 3) -> str:
    """A deliberately small markdown subset: paragraphs, ATX headings, bullet and numbered
    lists (flat), inline code, bold, italic, fenced code blocks and pipe tables.

    Everything is HTML-escaped; links and raw HTML are not supported (they stay as text).
    Headings are demoted to at least ``<h{min_heading}>`` so a body never outranks the
    section titles around it.
    """
    lines = text.replace("\r\n", "\n").split("\n")
    out: list[str] = []
    para: list[str] = []

    def flush():
        if para:
            out.append(f"<p>{_inline(' '.join(s.strip() for s in para))}</p>")
            para.clear()

    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        if stripped.startswith("```"):
            flush()
            lang = stripped[3:].strip()
            body = []
            i += 1
            while i < len(lines) and not lines[i].strip().startswith("```"):
                body.append(lines[i])
                i += 1
            cls = f' class="language-{html.escape(lang)}"' if lang else ""
            out.append(
                f"<pre><code{cls}>{html.escape(chr(10).join(body), quote=False)}</code></pre>"
            )
            i += 1  # skip the closing fence
            continue
        if not stripped:
            flush()
            i += 1
            continue
        m = _HEADING.match(line)
        if m:
            flush()
            level = min(6, max(min_heading, len(m.group(1))))
            out.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
            i += 1
            continue
        if "|" in stripped and i + 1 < len(lines) and _TABLE_SEP.match(lines[i + 1]):
            flush()
            header = _split_row(line)
            aligns = []
            for cell in _split_row(lines[i + 1]):
                left, right = cell.startswith(":"), cell.endswith(":")
                aligns.append("center" if left and right else "right" if right else "")
            rows = []
            i += 2
            while i < len(lines) and "|" in lines[i] and lines[i].strip():
                rows.append(_split_row(lines[i]))
                i += 1
            out.append(_html_table(header, rows, aligns=aligns))
            continue
        m = _BULLET.match(line)
        if m:
            flush()
            tag = "ol" if m.group(1)[0].isdigit() else "ul"
            items = []
            while i < len(lines):
                m = _BULLET.match(lines[i])
                if m:
                    items.append([m.group(2)])
                elif lines[i].startswith((" ", "\t")) and lines[i].strip() and items:
                    items[-1].append(lines[i].strip())  # continuation of the last item
                else:
                    break
                i += 1
            lis = "".join(f"<li>{_inline(' '.join(it))}</li>" for it in items)
            out.append(f"<{tag}>{lis}</{tag}>")
            continue
        para.append(line)
        i += 1
    flush()
    return "\n".join(out)


# --------------------------------------------------------------------------- tables
def _cell(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float | np.floating):
        return "inf" if math.isinf(v) and v > 0 else f"{v:.6g}"
    if isinstance(v, Mapping | list | tuple):
        return json.dumps(v, default=str)
    return str(v)


def _html_table(header, rows, *, caption: str = "", aligns=()) -> str:
    def td(tag, c, k):
        a = aligns[k] if k < len(aligns) and aligns[k] else ""
        style = f' style="text-align:{a}"' if a else ""
        return f"<{tag}{style}>{_inline(c)}</{tag}>"

    cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
    head = "".join(td("th", c, k) for k, c in enumerate(header))
    body = "".join(
        "<tr>" + "".join(td("td", c, k) for k, c in enumerate(r)) + "</tr>" for r in rows
    )
    return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _md_table(header, rows) -> str:
    def esc(c):
        return c.replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(esc(c) for c in header) + " |"]
    lines.append("|" + "|".join("---" for _ in header) + "|")
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _table_cells(table: Mapping, where: str):
    try:
        header = [_cell(c) for c in table["header"]]
        rows = [[_cell(c) for c in r] for r in table["rows"]]
    except KeyError as exc:
        raise ValueError(f"{where} must have 'header' and 'rows', missing {exc}") from None
    for k, r in enumerate(rows):
        if len(r) != len(header):
            raise ValueError(
                f"{where}['rows'][{k}] has {len(r)} cells, the header has {len(header)}"
            )
    return header, rows
