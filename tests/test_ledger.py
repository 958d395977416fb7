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
    }


def _verdicts(ev):
    return {v.claim.split(")")[0] + ")": v.verdict for v in judge(ev, variants=("paper",))}


def test_every_claim_holds_on_the_all_good_evidence():
    got = _verdicts(_evidence())
    assert len(got) == len(CLAIMS) == 9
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
