"""CLI: ehss frequency-response and ehss identify (thin layers over ehss.analysis)."""

from __future__ import annotations

import json
from pathlib import Path

from ehss.cli import main

RECORD = Path(__file__).resolve().parents[1] / "examples" / "identification_record.csv"


def _reject(name):
    raise ValueError(name)


def test_frequency_response_command_writes_strict_files(tmp_path, capsys):
    out = tmp_path / "fr"
    rc = main(["frequency-response", "--controller", "sliding-mode", "--freqs", "20,100,600",
               "--amplitude", "0.01", "--settle-periods", "1", "--fit-periods", "2",
               "--settle-time", "0.3", "--phase-at", "50", "--out", str(out)])  # fmt: skip
    assert rc == 0
    data = json.loads((out / "summary.json").read_text(), parse_constant=_reject)
    assert [p["success"] for p in data["points"]] == [True, True, False]
    assert data["bandwidth_rad_s"] is None and "failed" in data["bandwidth_note"]
    assert abs(data["phase_lag_deg"][0]["lag_deg"]) < 1.0
    assert data["settings"]["controller"] == "sliding-mode"
    rows = (out / "frequency_response.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[3].split(",")[3] == ""  # failed point: empty cell
    assert (out / "bode.png").stat().st_size > 1000
    assert "2/3 points ok" in capsys.readouterr().out


def test_frequency_response_bad_input_exit_2(tmp_path, capsys):
    rc = main(["frequency-response", "--freqs", "10,5", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("ehss: error: frequencies must be strictly increasing")
    assert err.count("\n") == 1 and not (tmp_path / "x").exists()


def test_identify_command(tmp_path, capsys):
    out = tmp_path / "id"
    rc = main(["identify", str(RECORD), "--params", "bulk_modulus,leakage,damping",
               "--bounds", "damping=400:900", "--sources", "4", "--cycles", "2",
               "--out", str(out)])  # fmt: skip
    assert rc == 0
    data = json.loads((out / "fit.json").read_text(), parse_constant=_reject)
    assert data["parameters"]["damping"]["bounds"] == [400.0, 900.0]
    assert {"fit.csv", "fit.png", "fit.json"} <= {p.name for p in out.iterdir()}
    assert "bulk_modulus = " in capsys.readouterr().out


def test_identify_bad_record_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    lines = ["t_s,u_A,x_m"] + [f"{i * 1e-3},0,{0.001 * i}" for i in range(12)]
    lines[6] = "0.005,0,1500"  # position in mm, not m
    bad.write_text("\n".join(lines) + "\n")
    rc = main(["identify", str(bad), "--params", "mass", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "row 6 (line 7): column x_m = 1500.0 exceeds 10 m" in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()
