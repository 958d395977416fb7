"""Map the paper's equation labels (MyEq4, MyEq99, ...) to the numbers the paper prints.

The code cites LaTeX labels; a reader of the PDF sees numbers. LaTeX numbers every
``equation`` once and every row of an ``align``/``eqnarray`` unless it carries
``\\nonumber``/``\\notag``; starred environments are not numbered. This script counts them
in the paper's LaTeX source and prints a Markdown table (docs/equations.md was made with it):

    python scripts/equation_numbers.py PAPER.tex
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ENV = re.compile(r"\\begin\{(equation|align|eqnarray|gather|multline)(\*?)\}(.*?)\\end\{\1\2\}",
                 re.S)  # fmt: skip


def numbers(tex: str) -> list[tuple[int, str]]:
    """(printed number, label) in order; label '' for unlabelled numbered rows."""
    out, n = [], 0
    for m in ENV.finditer(tex):
        kind, star, body = m.group(1), m.group(2), m.group(3)
        if star:
            continue
        rows = [body] if kind in ("equation", "multline") else re.split(r"\\\\(?!\w)", body)
        if kind == "equation" or kind == "multline":
            n += 1
            labels = re.findall(r"\\label\{([^}]*)\}", body)
            out.append((n, labels[0] if labels else ""))
            continue
        pending, first = [], None
        for row in rows:
            labels = re.findall(r"\\label\{([^}]*)\}", row)
            if not row.strip() or re.search(r"\\(nonumber|notag)", row):
                pending += labels  # on an unnumbered row: shown beside the block's number
                continue
            n += 1
            first = first or n
            out.append((n, labels[0] if labels else ""))
        out += [(first or n, lab + " *") for lab in pending]
    return out


def main(paths) -> None:
    tex = "".join(Path(p).read_text(errors="replace") for p in paths)
    print("| label in the code | printed equation |")
    print("|---|---|")
    for num, label in sorted(numbers(tex), key=lambda x: x[0]):
        if label:
            print(f"| {label} | ({num}) |")
    print()
    print(
        "\\* the label sits on an unnumbered row of an align block; the number is the block's "
        "(LaTeX's own cross-reference to such a label prints the previous number)."
    )


if __name__ == "__main__":
    main(sys.argv[1:])
