"""The claims ledger: each verdict follows from the numbers, and flips when they do."""

from __future__ import annotations

import copy

import pytest

from ehss.experiments.ledger import CLAIMS, FAILS, HOLDS, PARTLY, judge


def _m(success=True, ise=1e-3, late=5e-3, tv=0.1, osc=1, obj=0.2):
    return {"success": success, "ise": ise, "late_max_abs_e1": late, "total_variation_u": tv,
            "oscillations": osc, "objective": obj}  # fmt: skip


def _evidence():
    """A synthetic reproduction in which every claim holds for the paper variant."""
    refs = {}
    for ref in ("step:0.2", "step:0.3"):
        refs[ref] = {"ABC-BSC (paper)": _m(late=5e-3, tv=0.1, osc=0, ise=1e-3),
                     "SMC": _m(late=1e-3, tv=5.0, osc=4, ise=2e-3),
                     "BSC": _m(late=6e-3, tv=0.5, osc=2, ise=3e-3)}  # fmt: skip
    for ref in ("sum-of-sines:0.05", "sine:0.05"):
        refs[ref] = {"ABC-BSC (paper)": _m(late=2e-3, tv=0.1, ise=1e-4),
                     "SMC": _m(success=False, late=1.0, tv=9.0),
                     "BSC": _m(late=8e-3, tv=0.3, ise=5e-4)}  # fmt: skip
    return {
        "responses": refs,
        "table2": {
            "paper": {"spread_rel": 1e-5, "lam": 13.5585, "gamma_a": 1e-10, "objective": 2.1368}
        },  # fmt: skip
        "bound": {"paper": {"max_late": 1e-4, "bound": 2e-4}},
        "robustness": {
            "step:0.2": {
                "ABC-BSC (paper)": {
                    "failure_rate": 0.0,
                    "q95_objective": 0.22,
                    "nominal_objective": 0.21,
                    "q95_late": 6e-3,
                    "nominal_late": 5e-3,
                }
            }
        },  # fmt: skip
        "varying": {
            "m(t)": {
                "ABC-BSC (paper)": {"success": True, "late_max_abs_e1": 6e-3, "nominal_late": 5e-3}
            }
        },  # fmt: skip
        "spool": {"ABC-BSC (paper)": _spool()},
    }


def _spool(nominal=0.2, worse_below=None, fail_below=None):
    """Spool-sweep evidence: Obj = nominal x 1.1 at every bandwidth, 3x nominal below
    ``worse_below`` [Hz], failed below ``fail_below``."""
    rows = []
    for bw in (30000.0, 3000.0, 300.0, 100.0, 50.0, 10.0):
        ok = fail_below is None or bw >= fail_below
        obj = 3.0 * nominal if worse_below is not None and bw < worse_below else 1.1 * nominal
        rows.append((bw, ok, obj if ok else float("inf")))
    return {"nominal_objective": nominal, "keeps_down_to_hz": None, "loses_at_hz": None,
            "rows": rows}  # fmt: skip


def _verdicts(ev):
    return {v.claim.split(")")[0] + ")": v.verdict for v in judge(ev, variants=("paper",))}


def test_every_claim_holds_on_the_all_good_evidence():
    got = _verdicts(_evidence())
    assert len(got) == len(CLAIMS) == 10
    assert set(got.values()) == {HOLDS}, got


FLIPS = [
    ("(1)", lambda e: e["responses"]["step:0.2"]["SMC"].update(total_variation_u=0.01), PARTLY),
    ("(1)", lambda e: [m["SMC"].update(total_variation_u=0.01) for m in e["responses"].values()],
     FAILS),
    ("(2)", lambda e: [e["responses"][r]["SMC"].update(late_max_abs_e1=1.0)
                       for r in ("step:0.2", "step:0.3")], FAILS),
    ("(2)", lambda e: e["responses"]["step:0.3"]["SMC"].update(total_variation_u=0.5), PARTLY),
    ("(3)", lambda e: e["responses"]["step:0.3"]["BSC"].update(ise=1e-4), PARTLY),
    ("(3)", lambda e: e["responses"]["step:0.3"]["ABC-BSC (paper)"].update(
        ise=1.0, total_variation_u=99.0, oscillations=9), FAILS),
    ("(4)", lambda e: [e["responses"][r]["SMC"].update(success=True, late_max_abs_e1=3e-3)
                       for r in ("sum-of-sines:0.05", "sine:0.05")], FAILS),
    ("(5)", lambda e: e["responses"]["sine:0.05"]["BSC"].update(ise=1e-5), PARTLY),
    ("(6)", lambda e: e["table2"]["paper"].update(lam=16.0, objective=0.17), PARTLY),
    ("(6)", lambda e: e["table2"]["paper"].update(spread_rel=0.1), FAILS),
    ("(7)", lambda e: e["bound"]["paper"].update(max_late=3e-4), FAILS),
    ("(8)", lambda e: e["robustness"]["step:0.2"]["ABC-BSC (paper)"].update(failure_rate=0.1),
     FAILS),
    ("(8)", lambda e: e["robustness"]["step:0.2"]["ABC-BSC (paper)"].update(q95_late=0.1),
     FAILS),
    ("(9)", lambda e: e["varying"]["m(t)"]["ABC-BSC (paper)"].update(success=False), FAILS),
    # a 2x loss inside the real valves' band (50-300 Hz): partly; at 300 Hz: does not hold
    ("(10)", lambda e: e["spool"].update({"ABC-BSC (paper)": _spool(worse_below=200.0)}), PARTLY),
    ("(10)", lambda e: e["spool"].update({"ABC-BSC (paper)": _spool(fail_below=1000.0)}), FAILS),
    ("(10)", lambda e: e["spool"].update({"ABC-BSC (paper)": _spool(worse_below=40.0)}), HOLDS),
]  # fmt: skip


@pytest.mark.parametrize("claim, change, expected", FLIPS)
def test_a_change_in_the_numbers_flips_the_verdict(claim, change, expected):
    ev = copy.deepcopy(_evidence())
    change(ev)
    assert _verdicts(_evidence())[claim] == HOLDS
    assert _verdicts(ev)[claim] == expected


def test_missing_experiments_give_no_verdict_and_numbers_are_quoted():
    assert judge({}) == []
    ev = _evidence()
    del ev["robustness"]
    assert "(8)" not in _verdicts(ev)
    v = next(x for x in judge(_evidence(), ("paper",)) if x.claim.startswith("(6)"))
    assert "13.5585" in v.numbers and "2.1368" in v.numbers


def test_table2_findings_follow_the_numbers():
    """The report's Table 2 sentence is computed: it flips with where ABC lands and with
    the landscape's shape."""
    import numpy as np

    from ehss.experiments import resolve
    from ehss.experiments.kinds.table2 import _findings

    class Rep:
        def spec(self, key):
            return resolve(key)

    spec = resolve("table2")
    on = {"paper": {"best": {"lam": 16.0, "gamma_a": 1e-10, "objective": 0.17}}}
    inside = {"paper": {"best": {"lam": 13.6, "gamma_a": 1e-10, "objective": 0.2}}}
    lam, gam = np.linspace(9, 16, 4), np.geomspace(1e-10, 1e-7, 3)
    falling = np.tile(np.linspace(0.4, 0.2, 4), (3, 1))
    assert "on the upper bound" in _findings(Rep(), spec, on, {})
    assert "inside the box, at lambda = 13.6" in _findings(Rep(), spec, inside, {})
    text = _findings(Rep(), spec, on, {"landscape": {"paper": (lam, gam, falling)}})
    assert "falls monotonically" in text and "varies by at most 0 " in text
    bumpy = falling.copy()
    bumpy[1, 2] = 0.5
    text = _findings(Rep(), spec, on, {"landscape": {"paper": (lam, gam, bumpy)}})
    assert "does not fall monotonically" in text and "varies by at most 0.87" in text


# ------------------------------------------------------------------ fragile verdicts


def _flipping_recheck():
    """A second setting under which ABC-BSC (paper)'s run on the sum of sines ends at the
    pressure limit: claims (1) and (5), which read that run, would then hold only partly."""
    failed = _m(success=False, ise=float("inf"), late=float("inf"), tv=float("inf"))
    failed.update(message="load pressure |xi3| reached the supply/return difference P_d",
                  failure_time_s=14.0, step_rate=1.2e5, peak_pressure_ratio=1.0)  # fmt: skip
    return {
        "setting": "rtol 1e-08",
        "variant": None,
        "responses": {"sum-of-sines:0.05": {"ABC-BSC (paper)": failed}},
        "bound": {},
    }


def test_a_verdict_that_changes_under_a_recheck_is_fragile_and_left_out_of_the_tally():
    from ehss.experiments.ledger import FRAGILE, recheck_text, tally, tally_sentence

    ev = _evidence()
    ev["rechecks"] = [_flipping_recheck()]
    verdicts = judge(ev, variants=("paper",))
    v5 = next(v for v in verdicts if v.claim.startswith("(5)"))
    assert v5.verdict == FRAGILE and v5.as_run == HOLDS
    assert [o[:2] for o in v5.outcomes] == [("rtol 1e-08", PARTLY)]
    # the report row shows both outcomes, side by side
    text = recheck_text(v5)
    assert "as run: **holds**" in text and "rtol 1e-08: **partly**" in text
    assert "ISE inf vs BSC" in text and "ISE 0.0001 vs BSC" in v5.numbers
    # counted neither as holding nor as failing
    n = tally(verdicts)
    assert (n[HOLDS], n[PARTLY], n[FAILS], n[FRAGILE]) == (8, 0, 0, 2)
    assert tally_sentence("paper", verdicts) == (
        "paper: 8 of 10 claims hold, 0 partly, 0 do not, 2 fragile (counted in neither)"
    )
    assert next(v for v in verdicts if v.claim.startswith("(1)")).verdict == FRAGILE
    # a claim that reads other runs keeps its verdict and lists the recheck
    v3 = next(v for v in verdicts if v.claim.startswith("(3)"))
    assert v3.verdict == HOLDS and "same verdict under: rtol 1e-08" in recheck_text(v3)
    # a claim whose evidence no recheck repeats is not listed beside it
    v8 = next(v for v in verdicts if v.claim.startswith("(8)"))
    assert v8.verdict == HOLDS and v8.outcomes == () and recheck_text(v8) == "-"


def test_a_recheck_of_one_variant_leaves_the_other_alone():
    from ehss.experiments.ledger import FRAGILE

    ev = _evidence()
    for ref in ev["responses"]:
        ev["responses"][ref]["ABC-BSC (CE)"] = ev["responses"][ref]["ABC-BSC (paper)"]
    flip = _flipping_recheck()
    flip["variant"] = "certainty-equivalence"
    flip["responses"] = {"sum-of-sines:0.05": {"ABC-BSC (CE)": flip["responses"][
        "sum-of-sines:0.05"]["ABC-BSC (paper)"]}}  # fmt: skip
    ev["rechecks"] = [flip]
    got = {(v.claim[:3], v.variant): v.verdict for v in judge(ev)}
    assert got["(5)", "certainty-equivalence"] == FRAGILE
    assert got["(5)", "paper"] == HOLDS


def test_a_bound_that_a_recheck_breaks_is_fragile():
    from ehss.experiments.ledger import FRAGILE

    ev = _evidence()
    ev["rechecks"] = [{"setting": "gains of run 3", "variant": "paper", "responses": {},
                       "bound": {"paper": {"max_late": 1.0, "bound": 2e-4}}}]  # fmt: skip
    assert _verdicts(ev)["(7)"] == FRAGILE


# ------------------------------------------------------------------ degenerate evidence


def test_degenerate_evidence_is_not_judged_and_says_why():
    from ehss.experiments.ledger import NOT_JUDGED, tally

    ev = _evidence()
    for runs in ev["responses"].values():
        for m in runs.values():
            m["late_max_abs_e1"] = None
    ev["late_window"] = (10.0, 2.0)
    ev["bound"]["paper"]["max_late"] = None
    ev["robustness"]["step:0.2"]["ABC-BSC (paper)"].update(q95_late=None, nominal_late=None)
    ev["varying"]["m(t)"]["ABC-BSC (paper)"].update(late_max_abs_e1=None, nominal_late=None)
    ev["table2"]["paper"]["budget"] = (2, 6, 2)
    verdicts = judge(ev, variants=("paper",))
    got = {v.claim[:3]: v for v in verdicts}
    assert {k for k, v in got.items() if v.verdict == NOT_JUDGED} == {
        "(2)", "(4)", "(6)", "(7)", "(8)", "(9)"}  # fmt: skip
    assert "end at t = 2 s, before the late window t > 10 s" in got["(2)"].numbers
    assert "2 runs of colony 6, 2 cycles, not the paper's 8 of colony 50" in got["(6)"].numbers
    assert tally(verdicts)[HOLDS] == 4  # (1), (3), (5), (10): measured over the whole run


def test_a_failed_deciding_run_says_how_it_ended_and_how_the_tighter_setting_ends():
    from ehss.experiments.ledger import run_ends

    ev = _evidence()
    sos = ev["responses"]["sum-of-sines:0.05"]
    sos["ABC-BSC (paper)"] = _flipping_recheck()["responses"]["sum-of-sines:0.05"][
        "ABC-BSC (paper)"]  # fmt: skip
    sos["SMC"].update(message="state or valve current became non-finite (NaN or inf): the "
                      "loop diverged", failure_time_s=3.0, step_rate=1e4,
                      peak_pressure_ratio=0.5)  # fmt: skip
    tight = {"setting": "rtol 1e-08 (the figures' 1e-07)", "reference": "sum-of-sines:0.05",
             "label": "ABC-BSC (paper)", "success": True}  # fmt: skip
    rows = {(r[0], r[1]): r for r in run_ends(ev, {"runs": [tight]})}
    end = rows["sum-of-sines:0.05", "ABC-BSC (paper)"]
    assert end[2] == "as reproduced" and end[3].startswith("load pressure") and end[4] == "14"
    assert end[5] == "1.2e+05 (chattering)" and end[7] == "runs to the end"
    assert rows["sum-of-sines:0.05", "SMC"][7] == "not rerun (a fixed-step digital loop)"
    tight.update(success=False, message=sos["ABC-BSC (paper)"]["message"], failure_time_s=13.5,
                 step_rate=1e5, peak_pressure_ratio=1.0)  # fmt: skip
    again = run_ends(ev, {"runs": [tight]})
    mine = [r for r in again if r[1] == "ABC-BSC (paper)"]
    assert mine[0][7] == "the same end at t = 13.5 s"
    # the failed recheck is a row of its own
    assert mine[1][2] == "rtol 1e-08 (the figures' 1e-07)" and mine[1][4] == "13.5"


# ------------------------------------------------------------------ a quick reproduction

# The experiments the ledger reads, at less than the quick budget (the late window t > 10 s
# is empty at either horizon).
SMALL = {"all": {"t_final": 0.5, "n_runs": 2, "colony_size": 4, "max_cycles": 1,
                 "tuning_max_steps": 3000, "n_scenarios": 4}}  # fmt: skip
LEDGER_KEYS = ("table2", "fig5", "fig7", "fig9", "fig10", "robustness", "spool-dynamics")


@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    from ehss.experiments import reproduce

    out = tmp_path_factory.mktemp("quick")
    reproduce(LEDGER_KEYS, out=out, quick=True, config=SMALL)
    return out


def test_the_quick_reproduction_judges_nothing_from_degenerate_evidence(quick_out):
    import json

    from ehss.experiments.ledger import FRAGILE, NOT_JUDGED

    saved = json.loads((quick_out / "ledger" / "verdicts.json").read_text())
    got = {(v["claim"].split(")")[0] + ")", v["variant"]): v for v in saved["verdicts"]}
    assert len(got) == 20
    for claim in ("(2)", "(4)", "(6)", "(7)", "(8)", "(9)"):
        for variant in ("paper", "certainty-equivalence"):
            v = got[claim, variant]
            assert v["verdict"] == NOT_JUDGED, (claim, variant, v)
            why = "Table 2 ran 2 runs of colony 4, 1 cycles" if claim == "(6)" else (
                "the runs end at t = 0.5 s, before the late window t > 10 s")  # fmt: skip
            assert why in v["numbers"]
    for claim in ("(1)", "(3)", "(5)", "(10)"):
        for variant in ("paper", "certainty-equivalence"):
            assert got[claim, variant]["verdict"] in (HOLDS, PARTLY, FAILS, FRAGILE)
            assert got[claim, variant]["outcomes"], "the rechecks read the responses"
    for variant, n in saved["tally"].items():
        assert n[NOT_JUDGED] == 6 and sum(n.values()) == 10, variant
    text = (quick_out / "report.md").read_text()
    assert "| not judged at the quick budget | the runs end at t = 0.5 s" in text
    assert "late max\\|e1\\| 0 vs 0 m" not in text and "max \\|\\|e\\|\\|^2 inf" not in text
    assert "| ledger rechecks |" in text
    checks = json.loads((quick_out / "ledger" / "rechecks.json").read_text())
    settings = {r["setting"] for r in checks["runs"]}
    assert any(s.startswith("rtol 1e-08") for s in settings)
    assert any(s.startswith("the gains of Table 2 run") for s in settings)
    assert all(r["budget"] <= 5_000_000 for r in checks["runs"])


def test_status_table_prints_the_readme_rows_of_a_reproduction(quick_out, capsys):
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).parent.parent / "scripts" / "status_table.py"
    spec = importlib.util.spec_from_file_location("status_table", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(quick_out)]) == 0
    out, err = capsys.readouterr()
    rows = [r for r in out.splitlines() if r.startswith("| ") and not r.startswith("| result")]
    s = json.loads((quick_out / "table2" / "paper" / "summary.json").read_text())
    table2 = next(r for r in rows if r.startswith("| Table 2, paper reading"))
    assert f"{s['best']['objective']:.6f} at lambda" in table2 and "(colony 4, 1 cycles)" in table2
    rob = json.loads((quick_out / "robustness" / "robustness.json").read_text())
    rate = rob["evidence"]["robustness"]["step:0.2"]["SMC"]["failure_rate"]
    assert f"SMC {100 * rate:.1f} %" in next(r for r in rows if "Latin-hypercube" in r)
    ledger_row = next(r for r in rows if r.startswith("| Claims ledger"))
    assert "6 not judged at the quick budget" in ledger_row
    prov = json.loads((quick_out / "provenance.json").read_text())
    wall = next(r for r in rows if r.startswith("| Wall time"))
    assert f"{prov['wall_time_s']['total']:.0f} s" in wall and "at the quick budget" in wall
    spool = json.loads((quick_out / "spool_dynamics" / "summary.json").read_text())
    lost = spool["controllers"]["SMC"]["sweep"]["loses_at_hz"]
    cell = "SMC never" if lost is None else f"SMC {lost:g} Hz"
    assert cell in next(r for r in rows if r.startswith("| Spool bandwidth"))
    assert "no beyond results" in err  # beyond was not run: its row is left out
    assert mod.main([str(quick_out / "nothing")]) == 2


def test_a_spool_verdict_that_the_tighter_sweep_changes_is_fragile():
    from ehss.experiments.ledger import FRAGILE

    ev = _evidence()
    ev["rechecks"] = [{"setting": "spool sweep at rtol x 0.1", "variant": None,
                       "spool": {"ABC-BSC (paper)": _spool(fail_below=1000.0)}}]  # fmt: skip
    v = next(x for x in judge(ev, ("paper",)) if x.claim.startswith("(10)"))
    assert v.verdict == FRAGILE and v.as_run == HOLDS
    assert v.outcomes[0][:2] == ("spool sweep at rtol x 0.1", FAILS)
    assert "at 300 Hz failed" in v.outcomes[0][2] and "at 300 Hz Obj 0.22" in v.numbers
