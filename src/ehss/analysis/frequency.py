"""Frequency response of the closed loop by stepped sines, and the linear PID loop beside it.

For each frequency omega [rad/s] the loop tracks r(t) = A sin(omega t); after a transient
(``settle_periods`` periods, at least ``settle_time`` seconds) the last ``fit_periods`` whole
periods of r and of the position y = xi1 are fitted by least squares on
``[sin(omega t), cos(omega t), 1]`` (the constant absorbs the offset a constant disturbance
leaves). With fitted coefficients (a, b) the phasor is ``a + j b`` (``M sin(omega t + phi)``
has ``a = M cos phi``, ``b = M sin phi``) and the gain is ``H = Y / R``: |H| [m/m] and
arg H [deg]. The same routine (:func:`stepped_sine`, :func:`measure_gain`) serves the
nonlinear loop run by :func:`ehss.simulate.simulate` and any linear system run by
``control.forced_response``, so the fit is tested on a case with a known answer.

The -3 dB bandwidth is the lowest frequency where 20 log10 |H| falls to -3.0103 dB
(|H| = 1/sqrt 2), interpolated linearly in (log omega, dB) between the bracketing points;
the phase lag at a chosen frequency is -arg H interpolated in log omega on the unwrapped
phase.

Linear loop: the PID of :mod:`ehss.controllers.pid` (``k_p + k_i / s`` on e = r - y, the
filtered derivative ``k_d s / (tau_d s + 1)`` on the measurement, optional reference-velocity
feedforward F) closed around the plant linearised at rest
(:func:`ehss.analysis.linearize.equilibrium`, which holds the constant disturbance):
``T = G (C_e + F) / (1 + G (C_e + C_y))`` (:class:`LinearPID`).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..io import to_jsonable
from ..plant import PAPER, EHSSParams, Plant
from .linearize import equilibrium, jacobians

__all__ = [
    "FrequencyResponse",
    "LinearPID",
    "fit_fundamental",
    "measure_gain",
    "sine_grid",
    "stepped_sine",
    "frequency_response",
    "linear_stepped_sine",
    "pid_loop_response",
    "pid_closed_loop",
    "pid_gains_of",
    "bandwidth",
    "phase_lag_at",
    "parse_frequencies",
]

MINUS_3DB = 20.0 * math.log10(1.0 / math.sqrt(2.0))  # -3.0103 dB


# ----------------------------------------------------------------------------- fitting
def fit_fundamental(t, y, omega: float) -> complex:
    """Least-squares phasor of the fundamental of y(t) at omega [rad/s].

    Fits ``y ~ a sin(omega t) + b cos(omega t) + c`` and returns ``a + j b`` (units of y),
    so ``M sin(omega t + phi)`` gives ``M exp(j phi)``.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 4:
        raise ValueError(
            f"t and y must be 1-D of the same length >= 4, got {t.shape} and {y.shape}"
        )
    M = np.column_stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(M, y, rcond=None)
    return complex(coef[0], coef[1])


def measure_gain(t, r, y, omega: float, fit_periods: float) -> complex:
    """H = Y / R from the last ``fit_periods`` periods of the records r(t), y(t)."""
    t = np.asarray(t, dtype=float)
    period = 2.0 * math.pi / omega
    start = t[-1] - fit_periods * period
    window = t >= start - 1e-9 * period
    return fit_fundamental(t[window], y[window], omega) / fit_fundamental(
        t[window], r[window], omega
    )


def sine_grid(
    omega: float,
    *,
    settle_periods: float,
    fit_periods: float,
    settle_time: float,
    samples_per_period: int,
    quantum: float,
    max_sample_dt: float = 0.01,
) -> tuple[float, float]:
    """(t_final [s], sample_dt [s]) of one stepped-sine run at omega [rad/s].

    ``sample_dt`` is a multiple of ``quantum`` [s] (the fixed step of the engine's
    RK4/ZOH paths must divide it) with at least ``samples_per_period`` samples per period;
    ``t_final`` is a whole number of samples covering the transient and the fit window.
    """
    period = 2.0 * math.pi / omega
    dt = min(max_sample_dt, period / samples_per_period)
    dt = max(quantum, math.floor(dt / quantum + 1e-9) * quantum)
    horizon = max(settle_periods * period, settle_time) + fit_periods * period
    n = int(math.ceil(horizon / dt - 1e-9))
    return n * dt, dt


# ----------------------------------------------------------------------------- result
@dataclass
class FrequencyResponse:
    """Stepped-sine response: complex gain per frequency (NaN where the run failed).

    Attributes
    ----------
    omega : ndarray
        Frequencies [rad/s].
    gain : ndarray of complex
        H(j omega) = Y/R [m/m].
    success : ndarray of bool
    messages : list of str
    amplitude : float
        Reference amplitude A [m].
    wall_time : ndarray
        Seconds per point.
    settings : dict
        What produced it (for the JSON summary).
    """

    omega: np.ndarray
    gain: np.ndarray
    success: np.ndarray
    messages: list
    amplitude: float
    wall_time: np.ndarray
    settings: dict = field(default_factory=dict)

    @property
    def magnitude(self) -> np.ndarray:
        """|H| [m/m]."""
        return np.abs(self.gain)

    @property
    def magnitude_db(self) -> np.ndarray:
        """20 log10 |H| [dB]."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return 20.0 * np.log10(self.magnitude)

    @property
    def phase_deg(self) -> np.ndarray:
        """arg H [deg], unwrapped along frequency over the successful points."""
        out = np.full(self.omega.shape, np.nan)
        ok = self.success & np.isfinite(self.gain)
        if ok.any():
            out[ok] = np.degrees(np.unwrap(np.angle(self.gain[ok])))
        return out

    def bandwidth(self) -> float | None:
        """-3 dB bandwidth [rad/s] (see :func:`bandwidth`)."""
        ok = self.success & np.isfinite(self.gain)
        return bandwidth(self.omega[ok], self.magnitude_db[ok])

    def phase_lag_at(self, omegas) -> list[float]:
        """Phase lag -arg H [deg] at ``omegas`` [rad/s] (see :func:`phase_lag_at`), NaN where
        ``omegas`` lies outside the points that succeeded."""
        ok = self.success & np.isfinite(self.gain)
        w_ok = self.omega[ok]
        out = []
        for w in np.atleast_1d(np.asarray(omegas, dtype=float)):
            inside = w_ok.size and w_ok[0] * (1 - 1e-12) <= w <= w_ok[-1] * (1 + 1e-12)
            # a frequency beyond the points that succeeded has no measured lag (null)
            out += phase_lag_at(w_ok, self.phase_deg[ok], [w]) if inside else [math.nan]
        return out


def bandwidth(omega, magnitude_db) -> float | None:
    """Lowest omega [rad/s] where the magnitude falls to -3.0103 dB, log-interpolated.

    None if it stays above -3 dB over the measured band (or starts below it: then the
    loop does not track at the lowest frequency and no bandwidth is defined).
    """
    omega = np.asarray(omega, dtype=float)
    mdb = np.asarray(magnitude_db, dtype=float)
    if omega.size == 0 or mdb[0] < MINUS_3DB:
        return None
    below = np.nonzero(mdb < MINUS_3DB)[0]
    if below.size == 0:
        return None
    i = below[0]
    lw0, lw1 = math.log(omega[i - 1]), math.log(omega[i])
    f = (MINUS_3DB - mdb[i - 1]) / (mdb[i] - mdb[i - 1])
    return float(math.exp(lw0 + f * (lw1 - lw0)))


def phase_lag_at(omega, phase_deg, omegas) -> list[float]:
    """-phase [deg] at each of ``omegas`` [rad/s], interpolated linearly in log omega.

    Raises ValueError for a frequency outside the measured range.
    """
    omega = np.asarray(omega, dtype=float)
    out = []
    for w in np.atleast_1d(np.asarray(omegas, dtype=float)):
        if omega.size == 0 or not (omega[0] * (1 - 1e-12) <= w <= omega[-1] * (1 + 1e-12)):
            lo = omega[0] if omega.size else math.nan
            hi = omega[-1] if omega.size else math.nan
            raise ValueError(
                f"phase lag frequency must lie in the measured range [{lo:g}, {hi:g}] rad/s, "
                f"got {w:g}"
            )
        out.append(float(-np.interp(math.log(w), np.log(omega), phase_deg)))
    return out


# ----------------------------------------------------------------------------- runs
def stepped_sine(
    run,
    omegas,
    amplitude: float,
    *,
    settle_periods: float = 2.0,
    fit_periods: float = 3.0,
    settle_time: float = 0.5,
    samples_per_period: int = 50,
    quantum: float = 1e-5,
) -> FrequencyResponse:
    """Stepped-sine frequency response of any system behind ``run``.

    Parameters
    ----------
    run : callable
        ``run(omega, t_final, sample_dt) -> (t, r, y, ok, message)`` simulates the system
        under ``r = amplitude sin(omega t)`` on the grid ``0, sample_dt, ..., t_final`` [s].
    omegas : array_like
        Increasing frequencies [rad/s], > 0.
    amplitude : float
        A [m] (> 0).
    settle_periods, fit_periods, settle_time, samples_per_period, quantum
        See :func:`sine_grid`; the fit uses the last ``fit_periods`` periods.
    """
    omegas = _check_omegas(omegas)
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ValueError(f"amplitude must be a finite number > 0 [m], got {amplitude!r}")
    if not (fit_periods >= 1 and settle_periods >= 0 and settle_time >= 0):
        raise ValueError(
            "fit_periods must be >= 1 and settle_periods, settle_time >= 0, got "
            f"{fit_periods!r}, {settle_periods!r}, {settle_time!r}"
        )
    n = omegas.size
    gain = np.full(n, complex(np.nan, np.nan))
    success = np.zeros(n, dtype=bool)
    messages, wall = [], np.zeros(n)
    for i, w in enumerate(omegas):
        t_final, dt = sine_grid(
            w, settle_periods=settle_periods, fit_periods=fit_periods, settle_time=settle_time,
            samples_per_period=samples_per_period, quantum=quantum,
        )  # fmt: skip
        t0 = time.perf_counter()
        t, r, y, ok, message = run(w, t_final, dt)
        wall[i] = time.perf_counter() - t0
        messages.append(message)
        if ok and np.all(np.isfinite(y)):
            gain[i] = measure_gain(t, r, y, w, fit_periods)
            success[i] = True
    settings = {
        "amplitude_m": amplitude, "settle_periods": settle_periods, "fit_periods": fit_periods,
        "settle_time_s": settle_time, "samples_per_period": samples_per_period,
    }  # fmt: skip
    return FrequencyResponse(
        omega=omegas, gain=gain, success=success, messages=messages, amplitude=amplitude,
        wall_time=wall, settings=settings,
    )  # fmt: skip


def _check_omegas(omegas) -> np.ndarray:
    omegas = np.atleast_1d(np.asarray(omegas, dtype=float))
    if omegas.ndim != 1 or omegas.size == 0:
        raise ValueError(f"frequencies must be a non-empty 1-D list [rad/s], got {omegas!r}")
    if not np.all(np.isfinite(omegas)) or np.any(omegas <= 0):
        raise ValueError(f"frequencies must be finite and > 0 [rad/s], got {omegas.tolist()}")
    if np.any(np.diff(omegas) <= 0):
        raise ValueError(f"frequencies must be strictly increasing [rad/s], got {omegas.tolist()}")
    return omegas


def frequency_response(
    plant: Plant,
    controller,
    omegas,
    *,
    amplitude: float = 0.01,
    settle_periods: float = 2.0,
    fit_periods: float = 3.0,
    settle_time: float = 0.5,
    samples_per_period: int = 50,
    integrator=None,
) -> FrequencyResponse:
    """Stepped-sine response xi1/r of the nonlinear closed loop (any controller, any gains).

    Each frequency is one :func:`ehss.simulate.simulate` run of ``plant`` under
    ``controller`` with ``r = amplitude sin(omega t)`` (``SineSum(0, ((A, omega, 0),))``);
    a failed run (pressure limit, divergence) is a point with ``success=False`` and its
    message, never an exception.
    """
    from ..objective import Objective
    from ..references import SineSum
    from ..simulate import Integrator, simulate

    integrator = integrator or Integrator()
    quantum = controller.sample_period or integrator.dt

    def run(w, t_final, dt):
        ref = SineSum(0.0, ((amplitude, w, 0.0),), label=f"{amplitude:g} sin({w:g} t) m")
        obj = Objective(t_final=t_final, sample_dt=dt, t_late=0.0)
        res = simulate(plant, controller, ref, objective=obj, integrator=integrator)
        return res.t, res.r, res.x[:, 0], res.success, res.message

    _check_run_sizes(omegas, 3 + controller.n_states, settle_periods=settle_periods,
                     fit_periods=fit_periods, settle_time=settle_time,
                     samples_per_period=samples_per_period, quantum=quantum)  # fmt: skip
    out = stepped_sine(
        run, omegas, amplitude, settle_periods=settle_periods, fit_periods=fit_periods,
        settle_time=settle_time, samples_per_period=samples_per_period, quantum=quantum,
    )  # fmt: skip
    out.settings["controller"] = getattr(controller, "name", type(controller).__name__)
    out.settings["integrator"] = asdict(integrator)
    return out


def _check_run_sizes(omegas, n_states: int, **grid) -> None:
    """Refuse, before the first run, a frequency whose run would store more than
    :data:`ehss.simulate.MAX_OUTPUT_BYTES`, naming this command's own options."""
    from ..simulate import MAX_OUTPUT_BYTES

    for w in np.atleast_1d(np.asarray(omegas, dtype=float)):
        if not (math.isfinite(w) and w > 0):
            continue  # stepped_sine names a bad frequency
        t_final, dt = sine_grid(float(w), **grid)
        size = (t_final / dt + 1) * (n_states + 2) * 8
        if size > MAX_OUTPUT_BYTES:
            raise ValueError(
                f"at omega = {w:g} rad/s one run lasts {t_final:g} s and would store "
                f"{size / 2**30:.3g} GiB (limit {MAX_OUTPUT_BYTES / 2**30:g} GiB); raise the "
                "lowest of --freqs or lower --settle-periods, --fit-periods or --settle-time"
            )


def linear_stepped_sine(system, omegas, amplitude: float = 1.0, **grid) -> FrequencyResponse:
    """The stepped-sine measurement applied to a python-control LTI ``system``.

    Simulates ``control.forced_response(system, t, A sin(omega t))`` on the grid of
    :func:`sine_grid` and fits it with :func:`measure_gain` (the routine of the nonlinear
    loop). ``grid`` holds :func:`stepped_sine`'s keyword settings.
    """
    from ._control import require_control

    ct = require_control("ehss.analysis.linear_stepped_sine")

    def run(w, t_final, dt):
        t = np.arange(int(round(t_final / dt)) + 1) * dt
        r = amplitude * np.sin(w * t)
        resp = ct.forced_response(system, t, r)
        return t, r, np.asarray(resp.outputs).ravel(), True, "ok"

    return stepped_sine(run, omegas, amplitude, **grid)


# ----------------------------------------------------------------------------- PID loop
@dataclass(frozen=True)
class LinearPID:
    """A PID as numbers, for the linear loop (the registered ``pid`` maps onto it).

    ``U = (kp + ki/s) E - D(s) Y + F(s) R`` with E = R - Y and the filtered derivative
    ``D(s) = kd s / (tau_d s + 1)`` on the measurement (``derivative="measurement"``, as
    :mod:`ehss.controllers.pid`) or on the error (``"error"``: then it joins kp + ki/s).
    The reference-velocity feedforward ``F(s) = feedforward S s / (k sqrt(P_d / 2))`` uses
    the design constants ``design`` (S, k, P_d). Saturation is not in a linear loop.

    kp [A/m], ki [A/(m s)], kd [A s/m], tau_d [s] (> 0), feedforward [1].
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    tau_d: float = 1e-3
    feedforward: float = 0.0
    derivative: str = "measurement"
    design: EHSSParams = PAPER

    def __post_init__(self):
        for name, unit in (("kp", "A/m"), ("ki", "A/(m s)"), ("kd", "A s/m"),
                           ("feedforward", "1")):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ValueError(f"LinearPID.{name} must be a finite number [{unit}], got {v!r}")
        if not (math.isfinite(self.tau_d) and self.tau_d > 0):
            raise ValueError(f"LinearPID.tau_d must be a finite number > 0 [s], got {self.tau_d!r}")
        if self.derivative not in ("measurement", "error"):
            raise ValueError(
                f"LinearPID.derivative must be 'measurement' or 'error', got {self.derivative!r}"
            )

    @property
    def feedforward_gain(self) -> float:
        """feedforward S / (k sqrt(P_d / 2)) [A s/m]."""
        d = self.design
        return (
            self.feedforward
            * d.piston_area
            / (d.valve_gain * math.sqrt(0.5 * d.pressure_difference))
        )

    def parts(self, omega):
        """(C_e, C_y, F) at j omega: error, measurement and reference paths [A/m]."""
        s = 1j * np.asarray(omega, dtype=float)
        pi = self.kp + self.ki / s
        d = self.kd * s / (self.tau_d * s + 1.0)
        ff = self.feedforward_gain * s
        if self.derivative == "error":
            return pi + d, 0.0 * s, ff
        return pi, d, ff


def _plant_response(plant: Plant, omega) -> np.ndarray:
    """G(j omega) = C (j omega I - A)^-1 B [m/A] of the plant linearised at rest."""
    A, B = jacobians(plant, equilibrium(plant, 0.0))
    eye = np.eye(3)
    return np.array([np.linalg.solve(1j * w * eye - A, B)[0, 0] for w in np.atleast_1d(omega)])


def pid_loop_response(plant: Plant, pid: LinearPID, omega) -> np.ndarray:
    """T(j omega) = G (C_e + F) / (1 + G (C_e + C_y)) [m/m] on the linearised plant (numpy)."""
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    G = _plant_response(plant, omega)
    ce, cy, ff = pid.parts(omega)
    return G * (ce + ff) / (1.0 + G * (ce + cy))


def pid_closed_loop(plant: Plant, pid: LinearPID):
    """The linear PID loop r -> xi1 as a python-control ``TransferFunction``.

    The plant is :func:`ehss.analysis.linearize` at rest (:func:`equilibrium` at 0 m).
    """
    from ._control import require_control
    from .linearize import linearize

    ct = require_control("ehss.analysis.pid_closed_loop")
    G = linearize(plant, equilibrium(plant, 0.0)).tf
    s = ct.tf("s")
    d = pid.kd * s / (pid.tau_d * s + 1)
    ce = pid.kp + pid.ki / s + (d if pid.derivative == "error" else 0)
    cy = d if pid.derivative == "measurement" else 0 * s
    # G (C_e + F) / (1 + G (C_e + C_y)); F = f s is improper alone, G F is proper
    loop = ct.feedback(G, ce + cy) * ce
    if pid.feedforward_gain:
        loop = loop + ct.feedback(G, ce + cy) * (pid.feedforward_gain * s)
    return ct.minreal(loop, verbose=False)


def pid_gains_of(controller) -> LinearPID | None:
    """The registered ``pid`` controller as a :class:`LinearPID`; None for other kinds."""
    if getattr(controller, "name", None) != "pid":
        return None
    g = controller.gains
    return LinearPID(
        kp=float(g.kp), ki=float(g.ki), kd=float(g.kd), tau_d=float(g.tau_d),
        feedforward=float(getattr(controller, "feedforward", 0.0)), derivative="measurement",
        design=getattr(controller, "design", PAPER),
    )  # fmt: skip


# ----------------------------------------------------------------------------- parsing, files
def parse_frequencies(text: str) -> np.ndarray:
    """``1,2,5,10`` or ``log:LO:HI:N`` (N log-spaced points) in rad/s."""
    text = text.strip()
    try:
        if text.startswith("log:"):
            parts = text[4:].split(":")
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            if not (0 < lo < hi and n >= 2):
                raise ValueError
            values = np.geomspace(lo, hi, n)
        else:
            values = np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise ValueError(
            "--freqs must be a comma list like 1,2,5,10 or log:LO:HI:N (0 < LO < HI, N >= 2) "
            f"in rad/s, got {text!r}"
        ) from None
    return _check_omegas(values)


def _cell(v) -> str:
    """A CSV number; empty where it is not finite (a failed run)."""
    return f"{v:.9g}" if math.isfinite(v) else ""


def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


FILES = ("summary.json", "frequency_response.csv", "bode.png")


def write_frequency_response(
    resp: FrequencyResponse,
    out,
    *,
    linear: np.ndarray | None = None,
    phase_at=(),
    settings: dict | None = None,
    title: str = "",
) -> dict:
    """Write ``frequency_response.csv``, ``summary.json`` and ``bode.png`` into ``out``
    together (temporaries renamed into place, summary.json last; a symbolic link among
    them is refused).

    ``linear`` is the linear loop's T(j omega) on ``resp.omega`` (or None). Returns the
    summary written to JSON (strict: non-finite numbers are null).
    """
    out = Path(out)
    phase_lags = resp.phase_lag_at(phase_at) if len(phase_at) else []
    mdb, ph = resp.magnitude_db, resp.phase_deg
    lin_db = lin_ph = None
    if linear is not None:
        lin_db = 20 * np.log10(np.abs(linear))
        lin_ph = np.degrees(np.unwrap(np.angle(linear)))
    from ..io import OutputSet, refuse_symlinks

    refuse_symlinks(out, FILES)
    with OutputSet(out, last="summary.json") as files:
        _write_points(files.path("frequency_response.csv"), resp, mdb, ph, linear, lin_db,
                      lin_ph)  # fmt: skip
        summary = _summary(resp, mdb, ph, linear, lin_db, lin_ph, phase_at, phase_lags,
                           settings)  # fmt: skip
        from .plots import plot_bode

        plot_bode(resp, files.path("bode.png"), linear=linear, title=title)
        files.write_json("summary.json", summary)
    return summary


def _write_points(path, resp, mdb, ph, linear, lin_db, lin_ph) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        head = ["omega_rad_s", "f_Hz", "magnitude_m_per_m", "magnitude_dB", "phase_deg",
                "success", "wall_time_s", "message"]  # fmt: skip
        if linear is not None:
            head += ["linear_magnitude_dB", "linear_phase_deg"]
        w.writerow(head)
        for i, om in enumerate(resp.omega):
            row = [f"{om:.9g}", f"{om / (2 * math.pi):.9g}", _cell(resp.magnitude[i]),
                   _cell(mdb[i]), _cell(ph[i]), int(resp.success[i]),
                   f"{resp.wall_time[i]:.4g}", resp.messages[i]]  # fmt: skip
            if linear is not None:
                row += [_cell(lin_db[i]), _cell(lin_ph[i])]
            w.writerow(row)


def _summary(resp, mdb, ph, linear, lin_db, lin_ph, phase_at, phase_lags, settings) -> dict:
    bw = resp.bandwidth()
    ok = resp.success
    top = float(resp.omega[ok].max()) if ok.any() else None
    note = None
    if bw is None:
        note = "magnitude does not cross -3 dB within the measured band"
        if (~ok).any():
            note += f"; {int((~ok).sum())} point(s) failed (see points), highest run ok at "
            note += f"{top:g} rad/s" if top is not None else "none"
    summary = {
        "bandwidth_rad_s": _finite(bw),
        "bandwidth_Hz": _finite(bw / (2 * math.pi)) if bw is not None else None,
        "bandwidth_note": note,
        "highest_ok_omega_rad_s": top,
        "phase_lag_deg": [
            {"omega_rad_s": float(o), "lag_deg": _finite(v)}
            for o, v in zip(np.atleast_1d(phase_at), phase_lags, strict=True)
        ],
        "points": [
            {
                "omega_rad_s": float(o),
                "magnitude_dB": _finite(mdb[i]),
                "phase_deg": _finite(ph[i]),
                "success": bool(resp.success[i]),
                "message": resp.messages[i],
                "wall_time_s": float(resp.wall_time[i]),
            }
            for i, o in enumerate(resp.omega)
        ],  # fmt: skip
        "n_failed": int((~resp.success).sum()),
        "linear": None,
        "settings": to_jsonable({**resp.settings, **(settings or {})}),
    }
    if linear is not None:
        lbw = bandwidth(resp.omega, lin_db)
        summary["linear"] = {
            "bandwidth_rad_s": _finite(lbw),
            "phase_lag_deg": [
                {"omega_rad_s": float(o), "lag_deg": _finite(v)}
                for o, v in zip(
                    np.atleast_1d(phase_at),
                    phase_lag_at(resp.omega, lin_ph, phase_at) if len(phase_at) else [],
                    strict=True,
                )
            ],  # fmt: skip
        }
    return summary
