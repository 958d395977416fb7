"""Make the synthetic identification record ``examples/identification_record.csv``.

The truth is the paper's vibrator-ground plant (Table 1, MyEq85 load) with three parameters
moved off Table 1 (bulk modulus, leakage, viscous damping) and no disturbance. It is driven
open loop by a zero-mean multisine valve current held between 1 kHz samples, after 50 ms at
rest; the states are integrated with scipy Radau (rtol 1e-10) interval by interval, an
integrator other than the RK4 the fit uses. Position and load pressure get seeded Gaussian
noise. The true values, noise levels and seed go to ``identification_record.json``.

Run: ``python examples/make_identification_record.py`` (about 10 s).
"""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np

from ehss.analysis.identify import apply_parameters, simulate_open_loop
from ehss.plant import Disturbance, plant_from_name

HERE = Path(__file__).resolve().parent
TRUTH = {"bulk_modulus": 1.8e9, "leakage": 6.0e-12, "damping": 700.0}  # [Pa, m^3/(s Pa), kg/s]
SEED = 20261215
DT = 1e-3  # sample period [s]
T_END = 0.6  # [s]
T_REST = 0.05  # [s] at rest before the excitation
SIGMA_X = 2e-6  # position noise [m]
SIGMA_P = 2e4  # pressure noise [Pa]
# multisine: (amplitude [A], omega [rad/s]) spanning the band up to past omega_h ~ 530 rad/s
TONES = [(2e-4, 15.0), (1.5e-4, 40.0), (1e-4, 110.0), (6e-5, 260.0), (3e-5, 480.0),
         (3e-5, 620.0), (4e-5, 900.0)]  # fmt: skip


def make(path_csv: Path = HERE / "identification_record.csv") -> dict:
    rng = np.random.default_rng(SEED)
    base = plant_from_name("vibrator-ground", disturbance=Disturbance.zero())
    plant = apply_parameters(base, TRUTH)
    t = np.round(np.arange(int(round(T_END / DT)) + 1) * DT, 12)
    phases = rng.uniform(0, 2 * np.pi, len(TONES))
    tau = np.clip(t - T_REST, 0.0, None)
    u = sum(
        a * np.sin(w * tau + ph) - a * np.sin(ph) for (a, w), ph in zip(TONES, phases, strict=True)
    )
    u = np.where(t < T_REST, 0.0, u)
    X = simulate_open_loop(plant, t, u, (0.0, 0.0, 0.0), method="radau", rtol=1e-10)
    x = X[:, 0] + rng.normal(0.0, SIGMA_X, t.size)
    p = X[:, 2] + rng.normal(0.0, SIGMA_P, t.size)
    with open(path_csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t_s", "u_A", "x_m", "p_Pa"])
        for row in zip(t, u, x, p, strict=True):
            w.writerow([f"{row[0]:.6f}", f"{row[1]:.9e}", f"{row[2]:.9e}", f"{row[3]:.6e}"])
    meta = {
        "truth": TRUTH,
        "base_plant": "vibrator-ground, Disturbance.zero(), Table 1 otherwise",
        "params_table1": {k: getattr(dataclasses.replace(base.params), k) for k in TRUTH},
        "seed": SEED, "sample_period_s": DT, "duration_s": T_END, "rest_s": T_REST,
        "noise_std": {"x_m": SIGMA_X, "p_Pa": SIGMA_P},
        "tones_A_rad_s": TONES, "integrator": "scipy Radau per held-current interval, rtol 1e-10",
        "peak": {"x_m": float(np.abs(X[:, 0]).max()), "p_Pa": float(np.abs(X[:, 2]).max()),
                 "u_A": float(np.abs(u).max())},
    }  # fmt: skip
    path_csv.with_suffix(".json").write_text(json.dumps(meta, indent=2))
    return meta


if __name__ == "__main__":
    print(json.dumps(make(), indent=2))
