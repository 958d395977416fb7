"""Print the README's "Current results" rows that a reproduction folder gives.

    python scripts/status_table.py results/

Reads what ``ehss reproduce`` wrote (``table2/<variant>/summary.json``,
``beyond/<controller>/summary.json``, ``robustness/robustness.json``,
``ledger/verdicts.json``, ``ledger/rechecks.json``, ``spool_dynamics/summary.json``,
``provenance.json``) and prints one
Markdown table row per result it finds, in the README's columns (result, value, reproduce
with), so the README's status is what the code produces. A result whose files are missing
is left out (and named on standard error). Exit status: 0, or 2 when the folder holds none
of them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

VARIANTS = ("paper", "certainty-equivalence")
SHORT = {"pid": "PID", "adaptive-robust": "ARC"}
# The order of the robustness row: the README's.
LABELS = ("ABC-BSC (CE)", "ABC-BSC (paper)", "SMC", "PID", "ARC", "BSC")


def _read(path: Path):
    """The JSON in ``path``, or None when it is missing or unreadable."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _g(v: float, d: int = 3) -> str:
    return f"{v:.{d}g}"


def table2_rows(out: Path) -> list[str]:
    rows = []
    for variant in VARIANTS:
        s = _read(out / "table2" / variant / "summary.json")
        if s is None:
            continue
        runs, best = s["runs"], s["best"]
        same = sum(math.isclose(r["lam"], best["lam"], rel_tol=1e-6) for r in runs)
        where = (
            f"in all {len(runs)} runs" if same == len(runs) else f"in {same} of {len(runs)} runs"
        )
        value = (
            f"{best['objective']:.6f} at lambda {_g(best['lam'], 6)} {where}, relative spread "
            f"{_g(s['objective_spread_rel'], 2)}"
        )
        if variant == "paper":
            what = f"Table 2, paper reading: best Obj of {len(runs)} ABC runs"
            spec = (_read(out / "config.json") or {}).get("table2", {})
            if "colony_size" in spec:
                what += f" (colony {spec['colony_size']}, {spec['max_cycles']} cycles)"
            value += " (paper: 2.1368 at lambda 13.5585)"
        else:
            what = "Table 2, certainty-equivalence reading"
        rows.append(f"| {what} | {value} | `ehss reproduce table2` |")
    return rows


def beyond_rows(out: Path) -> list[str]:
    parts = []
    for name, short in SHORT.items():
        s = _read(out / "beyond" / name / "summary.json")
        if s is None:
            continue
        on = [
            g
            for g, v in s["best"]["gains"].items()
            if g in s.get("bounds", {}) and any(math.isclose(v, b) for b in s["bounds"][g])
        ]
        note = f"; gain {', '.join(on)} on its bound" if on else ""
        parts.append(f"{_g(s['best']['objective'])} ({short}{note})")
    if not parts:
        return []
    return [
        "| PID and ARC tuned by ABC on the Table 2 problem | Obj " + ", ".join(parts)
        + " | `ehss reproduce beyond` |"
    ]  # fmt: skip


def robustness_rows(out: Path) -> list[str]:
    s = _read(out / "robustness" / "robustness.json")
    if s is None:
        return []
    rob = s["evidence"]["robustness"]
    refs = list(rob)
    labels = [lb for lb in LABELS if all(lb in rob[r] for r in refs)]
    cells = "; ".join(
        f"{lb} " + " / ".join(f"{100 * rob[r][lb]['failure_rate']:.1f} %" for r in refs)
        for lb in labels
    )
    return [
        f"| {s['n_scenarios']} Latin-hypercube plants (+-20 % on m_t, B, P_s, theta, leakage): "
        f"failed scenarios, {' / '.join(refs)} | {cells} | `ehss reproduce robustness` |"
    ]


def ledger_rows(out: Path) -> list[str]:
    s = _read(out / "ledger" / "verdicts.json")
    if s is None:
        return []
    parts = []
    for variant, n in s["tally"].items():
        reading = "paper reading" if variant == "paper" else variant
        text = f"{reading}: {n['holds']} hold, {n['partly']} partly, {n['does not hold']} "
        text += "does not" if n["does not hold"] == 1 else "do not"
        if n.get("fragile"):
            text += f", {n['fragile']} fragile"
        judged = n.get("not judged at the quick budget")
        if judged:
            text += f", {judged} not judged at the quick budget"
        parts.append(text)
    fragile = [
        f"{v['claim'].split(')')[0]}) {v['variant']}"
        for v in s["verdicts"]
        if v["verdict"] == "fragile"
    ]
    tail = f" (fragile: {', '.join(fragile)})" if fragile else ""
    n_claims = len({v["claim"] for v in s["verdicts"]})
    return [
        f"| Claims ledger ({n_claims} claims of the paper) | {'; '.join(parts)}{tail} | "
        "`ehss reproduce` |"
    ]


def spool_rows(out: Path) -> list[str]:
    s = _read(out / "spool_dynamics" / "summary.json")
    if s is None:
        return []
    cells = []
    for lb, e in s["controllers"].items():
        lost = e["sweep"]["loses_at_hz"]
        cells.append(f"{lb} {lost:g} Hz" if lost is not None else f"{lb} never")
    return [
        f"| Spool bandwidth at which each controller loses 2x its Obj (swept "
        f"{max(s['bandwidths_hz']):g} Hz to {min(s['bandwidths_hz']):g} Hz; real servo "
        f"valves 50-300 Hz) | {'; '.join(cells)} | `ehss reproduce spool-dynamics` |"
    ]


def time_rows(out: Path) -> list[str]:
    p = _read(out / "provenance.json")
    if p is None:
        return []
    t = p["wall_time_s"]
    checks = _read(out / "ledger" / "rechecks.json")
    extra = f", the ledger's rechecks {checks['wall_time_s']:.0f} s after it" if checks else ""
    table2 = f" ({t['table2']:.0f} s)" if "table2" in t else ""
    budget = " at the quick budget" if p.get("quick") else ""
    return [
        f"| Wall time of the whole reproduction (Table 2 alone){budget} | "
        f"{t.get('total', float('nan')):.0f} s{table2}{extra} | `ehss reproduce` |"
    ]


ROWS = {
    "Table 2": table2_rows,
    "beyond": beyond_rows,
    "robustness": robustness_rows,
    "ledger": ledger_rows,
    "spool dynamics": spool_rows,
    "wall time": time_rows,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="a reproduction's --out folder (results/)")
    args = ap.parse_args(argv)
    rows = []
    for what, fn in ROWS.items():
        got = fn(args.folder)
        if not got:
            print(f"status_table: no {what} results in {args.folder}", file=sys.stderr)
        rows += got
    if not rows:
        print(f"status_table: {args.folder} holds no reproduction results", file=sys.stderr)
        return 2
    print("| result | value | reproduce with |")
    print("|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
