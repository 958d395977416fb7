"""``ehss plant FILE.toml [--json] [--out DIR]``: what an engineer checks before tuning.

Reads the ``[plant]`` table of a plant or problem file (docs/plants.md) and prints the
derived quantities of the axis: areas and area ratio, volumes, the hydraulic natural
frequency at mid-stroke and its minimum over the stroke, the valve's flows, the no-load
speeds, the stall forces and the valve's -90 degree frequency against the load's natural
frequency (the valve makers' 3x rule). ``--out`` also writes ``plant.json`` and a figure of
the natural frequency over the stroke.
"""

from __future__ import annotations

NAME = "plant"

_ROWS = (  # key, label, unit, scale
    ("area_a_m2", "area A (cap side)", "cm^2", 1e4),
    ("area_b_m2", "area B (rod side)", "cm^2", 1e4),
    ("area_ratio", "area ratio A/B", "", 1.0),
    ("volume_a_at_mid_stroke_m3", "volume A at mid-stroke", "cm^3", 1e6),
    ("volume_b_at_mid_stroke_m3", "volume B at mid-stroke", "cm^3", 1e6),
    ("natural_frequency_mid_stroke_hz", "natural frequency at mid-stroke", "Hz", 1.0),
    ("natural_frequency_min_hz", "lowest natural frequency", "Hz", 1.0),
    ("natural_frequency_min_position_m", "  at position", "mm", 1e3),
    ("valve_flow_at_rated_drop_m3_per_s", "valve flow per land at the rated drop", "l/min", 6e4),
    ("valve_flow_at_supply_over_2_per_land_m3_per_s", "valve flow per land at (p_s - p_t)/2",
     "l/min", 6e4),
    ("extend_speed_no_load_m_per_s", "no-load extend speed", "m/s", 1.0),
    ("retract_speed_no_load_m_per_s", "no-load retract speed", "m/s", 1.0),
    ("stall_force_extend_n", "stall force extending", "kN", 1e-3),
    ("stall_force_retract_n", "stall force retracting", "kN", 1e-3),
    ("valve_phase90_hz", "valve -90 deg frequency", "Hz", 1.0),
    ("valve_to_load_frequency_ratio", "valve / lowest natural frequency", "", 1.0),
)  # fmt: skip


def add_parser(subparsers):
    p = subparsers.add_parser(
        NAME,
        help="derived quantities of an axis (natural frequency, speeds, forces)",
        description=__doc__.split("\n\n")[1],
    )
    p.add_argument("file", help="plant or problem file (.toml) with a [plant] table")
    p.add_argument("--json", action="store_true", help="print one strict JSON object")
    p.add_argument("--out", default=None, help="also write plant.json and a figure here")
    return p


def _figure(plant, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    c = plant.cylinder
    x = np.linspace(0.0, c.stroke, 401)
    f = plant.natural_frequency(x) / (2 * np.pi)
    ch = plant.characteristics()
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    ax.plot(x * 1e3, f, color="C0", label="hydraulic natural frequency")
    ax.plot(ch["natural_frequency_min_position_m"] * 1e3, ch["natural_frequency_min_hz"], "o",
            color="C3", label=f"minimum {ch['natural_frequency_min_hz']:.1f} Hz")  # fmt: skip
    if np.isfinite(ch["valve_phase90_hz"]):
        ax.axhline(ch["valve_phase90_hz"] / 3.0, color="C2", ls="--",
                   label="valve -90 deg frequency / 3")  # fmt: skip
    ax.set_xlabel("position from the retracted end [mm]")
    ax.set_ylabel("natural frequency [Hz]")
    ax.grid(True, ls=":")
    ax.legend(fontsize="small")
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)


def run(args) -> int:
    from ..io import OutputSet, check_out_dir, dumps_strict
    from ..plants import load_plant_file

    out = None if args.out is None else check_out_dir(args.out)
    plant = load_plant_file(args.file)
    ch = plant.characteristics()
    if out is not None:
        with OutputSet(out, last="plant.json") as files:
            _figure(plant, files.path("natural_frequency.png"))
            files.path("plant.json").write_text(dumps_strict(ch) + "\n", encoding="utf-8")
    if args.json:
        print(dumps_strict(ch))
        return 0
    width = max(len(label) for _, label, _, _ in _ROWS)
    for key, label, unit, scale in _ROWS:
        value = ch[key]
        text = "-" if value is None else f"{value * scale:.4g} {unit}".rstrip()
        print(f"{label:<{width}}  {text}")
    verdict = "met" if ch["valve_fast_enough_3x_rule"] else "NOT met"
    print(f"{'3x rule (valve >= 3 x load)':<{width}}  {verdict}")
    return 0

