"""Linearisation of the EHSS plant (MyEq4) and its python-control faces.

The plant of :mod:`ehss.plant` (states xi1 [m], xi2 [m/s], xi3 [Pa], input u [A]),

    xi1' = xi2 + d(t)                                                         (MyEq4a)
    xi2' = (S xi3 - b(xi2) xi2 - beta(xi) xi1) / m_t                          (MyEq4b)
    xi3' = (4 B / V_t) (k u R(P_d - sign(u) xi3) - alpha xi3 / (1 + gamma |u|) - S xi2)
                                                                              (MyEq4c)

with b(xi2) = b0 + c + a tanh(xi2 / v), beta = theta^T [1, xi1^2, xi2^2, xi3^2] and R the
orifice root (sqrt, with the laminar C1 quadratic below ``laminar_pressure``), is
differentiated by hand at an operating point (xi1, xi2, xi3, u). d(t) is an exogenous
velocity and drops out of the Jacobian; where the point is not an equilibrium, the drift
f(x0, u0) is kept beside the model (:attr:`Linearization.drift`).

Hydraulic natural frequency and damping of the valve-controlled piston (Merritt, *Hydraulic
Control Systems*, Wiley 1967, ch. 6; the same formulae are in Jelali & Kroll, *Hydraulic
Servo-systems*, Springer 2003)::

    omega_h = sqrt(4 B S^2 / (V_t m_t))                                        [rad/s]
    zeta_h  = (K_ce / S) sqrt(B m_t / V_t) + (B_p / (4 S)) sqrt(V_t / (B m_t))  [1]

where K_ce = -(dQ_L/dP_L) is the total flow-pressure coefficient (valve K_c plus leakage;
here ``k |u| R'(dp) + alpha / (1 + gamma |u|)``) and B_p the viscous damping. Merritt's
formulae neglect the load spring K and the product B_p K_ce; expanding the characteristic
polynomial of the linearised model gives ``omega ~ omega_h sqrt(1 + K/K_h + B_p K_ce/S^2)``,
K_h = 4 B S^2 / V_t: a 0.09 % shift for Table 1 (omega_h = 531.84 rad/s, pair at 532.33).

python-control is imported only by the functions that return its objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plant import (
    P_ALPHA,
    P_B,
    P_B0,
    P_FA,
    P_FC,
    P_FV,
    P_GAMMA,
    P_K,
    P_PD,
    P_PLAM,
    P_S,
    P_THETA,
    P_VT,
    Plant,
    mass_at,
    plant_rhs,
    pressure_difference_at,
    saturate_current,
)
from ._control import require_control

__all__ = [
    "OperatingPoint",
    "Linearization",
    "equilibrium",
    "jacobians",
    "linearize",
    "hydraulic_natural_frequency",
    "hydraulic_damping",
    "plant_iosystem",
    "model_jacobians",
    "STATE_LABELS",
]

STATE_LABELS = ("xi1", "xi2", "xi3")
STATE_UNITS = ("m", "m/s", "Pa")


@dataclass(frozen=True)
class OperatingPoint:
    """A point (state, input) at which the plant is linearised.

    Parameters
    ----------
    xi1 : float
        Rod position [m].
    xi2 : float
        Rod velocity [m/s].
    xi3 : float
        Load pressure [Pa]; must satisfy |xi3| < P_d of the plant.
    u : float
        Valve current [A].
    """

    xi1: float = 0.0
    xi2: float = 0.0
    xi3: float = 0.0
    u: float = 0.0

    def __post_init__(self):
        for name, unit in zip(("xi1", "xi2", "xi3", "u"), (*STATE_UNITS, "A"), strict=True):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(
                    f"OperatingPoint.{name} must be a finite number [{unit}], got {value!r}"
                )
            object.__setattr__(self, name, float(value))

    @property
    def state(self) -> np.ndarray:
        """(xi1 [m], xi2 [m/s], xi3 [Pa])."""
        return np.array([self.xi1, self.xi2, self.xi3])


def _as_point(operating_point) -> OperatingPoint:
    if isinstance(operating_point, OperatingPoint):
        return operating_point
    try:
        values = [float(v) for v in operating_point]
    except (TypeError, ValueError):
        raise ValueError(
            "operating_point must be an OperatingPoint or 4 numbers "
            f"(xi1 [m], xi2 [m/s], xi3 [Pa], u [A]), got {operating_point!r}"
        ) from None
    if len(values) != 4:
        raise ValueError(
            "operating_point must have 4 entries (xi1 [m], xi2 [m/s], xi3 [Pa], u [A]), "
            f"got {len(values)}"
        )
    return OperatingPoint(*values)


def _orifice(dp: float, p_lam: float) -> tuple[float, float]:
    """R(dp) [Pa^1/2] and R'(dp) [Pa^-1/2], as ``ehss.plant.orifice_root``."""
    if dp <= 0.0:
        return 0.0, 0.0
    if dp >= p_lam:
        root = math.sqrt(dp)
        return root, 0.5 / root
    sq = math.sqrt(p_lam)
    return dp * (3.0 - dp / p_lam) / (2.0 * sq), (3.0 - 2.0 * dp / p_lam) / (2.0 * sq)


def jacobians(plant: Plant, operating_point, *, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Analytic Jacobians A = df/dx (3 x 3) and B = df/du (3 x 1) of MyEq4.

    Parameters
    ----------
    plant : Plant
    operating_point : OperatingPoint or 4 numbers (xi1 [m], xi2 [m/s], xi3 [Pa], u [A])
    t : float
        Time [s] at which m_t(t) and P_d(t) are taken (they vary only with a
        ``Plant.variation``); the current limit is not applied (u is the valve's current).

    Returns
    -------
    A : ndarray, shape (3, 3)
        ``A[i, j] = d(xi_i')/d(xi_j)``, in SI units of (state i rate) / (state j).
    B : ndarray, shape (3, 1)
        d(xi_i')/du; only the pressure row is non-zero [Pa/(s A)].

    Notes
    -----
    At u = 0 the pressure row is not differentiable in u when xi3 != 0 (sign(u) switches the
    orifice); the mean of the two one-sided derivatives is returned, which is what a central
    difference converges to.
    """
    op = _as_point(operating_point)
    p = plant.to_vector()
    pd = float(pressure_difference_at(float(t), p))
    if abs(op.xi3) >= pd:
        raise ValueError(
            f"operating_point.xi3 (load pressure [Pa]) must satisfy |xi3| < P_d = "
            f"{pd:g} Pa, got {op.xi3!r}"
        )
    xi1, xi2, xi3, u = op.xi1, op.xi2, op.xi3, op.u
    m, S = float(mass_at(float(t), p)), p[P_S]
    th0, th1, th2, th3 = p[P_THETA : P_THETA + 4]
    beta = th0 + th1 * xi1**2 + th2 * xi2**2 + th3 * xi3**2
    tanh = math.tanh(xi2 / p[P_FV])
    b = p[P_B0] + p[P_FC] + p[P_FA] * tanh
    db = p[P_FA] * (1.0 - tanh * tanh) / p[P_FV]  # d b / d xi2
    A = np.zeros((3, 3))
    A[0, 1] = 1.0  # MyEq4a
    # MyEq4b: d/dx of (S xi3 - b(xi2) xi2 - beta(xi) xi1) / m
    A[1, 0] = -(beta + 2.0 * th1 * xi1 * xi1) / m
    A[1, 1] = -(b + db * xi2 + 2.0 * th2 * xi2 * xi1) / m
    A[1, 2] = (S - 2.0 * th3 * xi3 * xi1) / m
    # MyEq4c
    c = 4.0 * p[P_B] / p[P_VT]
    k, alpha, gamma, plam = p[P_K], p[P_ALPHA], p[P_GAMMA], p[P_PLAM]
    s = 1.0 if u > 0.0 else (-1.0 if u < 0.0 else 0.0)
    root, droot = _orifice(pd - s * xi3, plam)
    den = 1.0 + gamma * abs(u)
    A[2, 1] = -c * S
    A[2, 2] = -c * (k * abs(u) * droot + alpha / den)
    B = np.zeros((3, 1))
    if u != 0.0:
        B[2, 0] = c * (k * root + alpha * xi3 * gamma * s / (den * den))
    else:
        # mean of the one-sided slopes k R(P_d -+ xi3) +- alpha gamma xi3
        B[2, 0] = c * k * 0.5 * (_orifice(pd - xi3, plam)[0] + _orifice(pd + xi3, plam)[0])
    return A, B


def _drift(plant: Plant, op: OperatingPoint, t: float) -> np.ndarray:
    out = np.empty(3)
    plant_rhs(float(t), op.state, op.u, plant.to_vector(), out)
    return out


def equilibrium(plant: Plant, position: float = 0.0) -> OperatingPoint:
    """The operating point at rest at ``position`` [m] under the constant disturbance.

    The velocity is ``-d0`` (the disturbance offset of ``plant.disturbance``, its sinusoid
    ignored), so that xi1' = 0; xi3 balances the load (MyEq4b = 0) and u the flow (MyEq4c = 0).
    Raises ValueError where no such point exists within |xi3| < P_d.
    """
    from scipy.optimize import brentq

    if not math.isfinite(position):
        raise ValueError(f"position must be a finite number [m], got {position!r}")
    p = plant.to_vector()
    pd = p[P_PD]
    xi1, xi2 = float(position), -float(plant.disturbance.offset)
    th0, th1, th2, th3 = p[P_THETA : P_THETA + 4]
    b = p[P_B0] + p[P_FC] + p[P_FA] * math.tanh(xi2 / p[P_FV])

    def force(xi3):  # m * xi2' at (xi1, xi2, xi3)
        beta = th0 + th1 * xi1**2 + th2 * xi2**2 + th3 * xi3**2
        return p[P_S] * xi3 - b * xi2 - beta * xi1

    lo, hi = -0.999999 * pd, 0.999999 * pd
    if force(lo) * force(hi) > 0:
        raise ValueError(f"no equilibrium at position {position!r} m: the load force exceeds S P_d")
    xi3 = brentq(force, lo, hi, xtol=1e-9, rtol=1e-14)
    out = np.empty(3)

    def flow(u):
        plant_rhs(0.0, np.array([xi1, xi2, xi3]), u, p, out)
        return out[2]

    span = 1e-3
    while flow(-span) * flow(span) > 0:
        span *= 10.0
        if span > 1e3:
            raise ValueError(f"no valve current holds the equilibrium at position {position!r} m")
    u = brentq(flow, -span, span, xtol=1e-16, rtol=1e-14)
    return OperatingPoint(xi1, xi2, xi3, u)


def hydraulic_natural_frequency(plant: Plant) -> float:
    """omega_h = sqrt(4 B S^2 / (V_t m_t)) [rad/s] (Merritt 1967, ch. 6)."""
    p = plant.params
    return math.sqrt(4.0 * p.bulk_modulus * p.piston_area**2 / (p.total_volume * p.mass))


def hydraulic_damping(plant: Plant, flow_pressure_coefficient: float, damping: float) -> float:
    """zeta_h [1] of Merritt (1967, ch. 6).

    Parameters
    ----------
    plant : Plant
    flow_pressure_coefficient : float
        K_ce [m^3/(s Pa)]: valve flow-pressure coefficient plus leakage.
    damping : float
        B_p [kg/s]: viscous damping of the piston and load.
    """
    p = plant.params
    bm_v = p.bulk_modulus * p.mass / p.total_volume
    return flow_pressure_coefficient / p.piston_area * math.sqrt(bm_v) + damping / (
        4.0 * p.piston_area
    ) * math.sqrt(1.0 / bm_v)


@dataclass(frozen=True)
class Linearization:
    """The plant linearised at one operating point.

    ``x' ~ drift + A (x - x0) + B (u - u0)``, ``y = C x`` (position). ``ss`` and ``tf`` are
    python-control objects (valve current [A] to position [m]).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    operating_point: OperatingPoint
    drift: np.ndarray  # f(x0, u0) [m/s, m/s^2, Pa/s]; zero at an equilibrium
    flow_pressure_coefficient: float  # K_ce = -(V_t / 4B) d(xi3')/d(xi3) [m^3/(s Pa)]
    flow_gain: float  # K_q = (V_t / 4B) d(xi3')/du [m^3/(s A)]
    tangent_damping: float  # B_p = -m_t d(xi2')/d(xi2) [kg/s]
    tangent_stiffness: float  # K = -m_t d(xi2')/d(xi1) [N/m]
    ss: object  # control.StateSpace
    tf: object  # control.TransferFunction, u [A] -> xi1 [m]

    def modes(self) -> dict:
        """Natural frequency [rad/s] and damping [1] of the complex pole pair, real pole [1/s].

        Returns ``{"omega": ..., "zeta": ..., "real_pole": ...}``; ``omega`` and ``zeta`` are
        None if A has no complex pair.
        """
        eig = np.linalg.eigvals(self.A)
        cplx = eig[np.abs(eig.imag) > 1e-9 * np.abs(eig).max()]
        real = eig[np.abs(eig.imag) <= 1e-9 * np.abs(eig).max()].real
        out = {"omega": None, "zeta": None, "real_pole": float(real[0]) if real.size else None}
        if cplx.size:
            lam = cplx[0]
            out["omega"] = float(abs(lam))
            out["zeta"] = float(-lam.real / abs(lam))
        return out

    def frequency_response(self, omega) -> np.ndarray:
        """G(j omega) = C (j omega I - A)^-1 B + D [m/A] at omega [rad/s] (numpy, no control)."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        eye = np.eye(self.A.shape[0])
        g = [
            (self.C @ np.linalg.solve(1j * w * eye - self.A, self.B) + self.D)[0, 0] for w in omega
        ]
        return np.array(g)


def linearize(plant: Plant, operating_point, *, t: float = 0.0) -> Linearization:
    """Linearise MyEq4 at ``operating_point``; return ``ss`` and the u -> xi1 ``tf``.

    Parameters
    ----------
    plant : Plant
    operating_point : OperatingPoint or 4 numbers (xi1 [m], xi2 [m/s], xi3 [Pa], u [A])
        Use :func:`equilibrium` for a point at rest.
    t : float
        Time [s] of the drift f(x0, u0) (it holds d(t)) and of m_t(t), P_d(t).

    Returns
    -------
    Linearization
        ``A``, ``B``, ``C``, ``D``, the python-control ``StateSpace`` ``ss`` (states xi1
        [m], xi2 [m/s], xi3 [Pa]; input u [A]; output xi1 [m]) and the ``TransferFunction``
        ``tf`` from valve current to position.
    """
    ct = require_control("ehss.analysis.linearize")
    op = _as_point(operating_point)
    A, B = jacobians(plant, op, t=t)
    C = np.array([[1.0, 0.0, 0.0]])
    D = np.zeros((1, 1))
    ss = ct.ss(A, B, C, D, states=list(STATE_LABELS), inputs=["u"], outputs=["xi1"],
               name="ehss-linear")  # fmt: skip
    # A has the chain structure u -> xi3 -> xi2 -> xi1 (A[0, 1] = 1, A[2, 0] = 0), so the
    # numerator of C adj(sI - A) B is the constant A[1, 2] B[2]; ss2tf leaves round-off terms.
    tf = ct.tf([A[1, 2] * B[2, 0]], np.real(np.poly(A)), inputs=["u"], outputs=["xi1"],
               name="ehss-valve-position")  # fmt: skip
    hyd = plant.params.total_volume / (4.0 * plant.params.bulk_modulus)
    return Linearization(
        A=A, B=B, C=C, D=D, operating_point=op, drift=_drift(plant, op, t), ss=ss, tf=tf,
        flow_pressure_coefficient=float(-A[2, 2] * hyd), flow_gain=float(B[2, 0] * hyd),
        tangent_damping=float(-A[1, 1] * plant.params.mass),
        tangent_stiffness=float(-A[1, 0] * plant.params.mass),
    )  # fmt: skip


def plant_iosystem(plant: Plant, *, full_state: bool = False):
    """The nonlinear plant as a python-control ``NonlinearIOSystem``.

    States (xi1 [m], xi2 [m/s], xi3 [Pa]); input u [A]; output xi1 [m], or all three states
    with ``full_state=True`` (what a state-feedback controller block needs). The update
    function calls the compiled right-hand side :func:`ehss.plant.plant_rhs` (MyEq4, with the
    plant's disturbance d(t), load model, variations and current limit), so
    ``control.input_output_response(sys, T, U, X0)`` simulates the model ``ehss.simulate``
    integrates.
    """
    ct = require_control("ehss.analysis.plant_iosystem")
    pp = plant.to_vector()

    def updfcn(t, x, u, params):
        out = np.empty(3)
        current = saturate_current(float(np.ravel(u)[0]), pp)  # Plant.current_limit
        plant_rhs(float(t), np.asarray(x, dtype=float), current, pp, out)
        return out

    def outfcn(t, x, u, params):
        return np.array(x[:3]) if full_state else np.array([x[0]])

    outputs = list(STATE_LABELS) if full_state else ["xi1"]
    return ct.nlsys(
        updfcn, outfcn, states=list(STATE_LABELS), inputs=["u"], outputs=outputs,
        name="ehss-plant",
    )  # fmt: skip


# Relative step of model_jacobians' central differences (about the cube root of machine
# epsilon: truncation and round-off errors of the same order, ~1e-11 relative).
FD_STEP = 6e-6


def model_jacobians(plant, state, u: float, *, t: float = 0.0, scale=None):
    """Jacobians A = df/dx and B = df/du of any registered plant model (ehss.plants.registry)
    at ``state`` and valve current ``u`` [A], by central differences through the compiled
    dispatch the kernels call (docs/plants.md, "The plant seam").

    ``state``: the model's own states, the measured block (xi1 [m], xi2 [m/s], xi3 [Pa])
    followed by its tail (``plant.tail_labels``), e.g. ``np.concatenate([plant.initial_signals(),
    plant.initial_tail()])``. ``scale``: a magnitude per state for the step (default 0.01 m,
    0.1 m/s, 1e6 Pa and the model's ``tail_scale()``). Returns (A, B), n x n and n x 1; the
    current limit is not applied (the model's own response to u).
    """
    from ..plants.registry import is_plant, plant_rates, plant_signals

    if not is_plant(plant):
        raise ValueError(f"plant must be a registered plant model, got {type(plant).__name__}")
    x0 = np.asarray(state, dtype=float)
    n = 3 + len(plant.tail_labels)
    if x0.shape != (n,):
        raise ValueError(f"state must hold the model's {n} states ({', '.join(STATE_LABELS)}, "
                         f"{', '.join(plant.tail_labels)}), got shape {x0.shape}")  # fmt: skip
    pp = plant.kernel_vector()
    if scale is None:
        scale = np.concatenate([[0.01, 0.1, 1e6], plant.tail_scale()])

    def f(x, current):
        out = np.empty(n)
        plant_rates(float(t), x, float(current), plant_signals(float(t), x, pp)[3], pp, out)
        return out

    A = np.empty((n, n))
    for j in range(n):
        h = FD_STEP * max(abs(x0[j]), float(scale[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (f(xp, u) - f(xm, u)) / (2.0 * h)
    hu = FD_STEP * max(abs(u), 1e-3)
    B = ((f(x0, u + hu) - f(x0, u - hu)) / (2.0 * hu))[:, None]
    return A, B
