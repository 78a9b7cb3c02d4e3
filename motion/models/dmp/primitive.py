"""Dynamic Movement Primitives as in the paper's eqs. (1)-(3), one per segment and channel.

Transformation system (per channel)::

    tau * dz/dt = alpha_z * (beta_z * (g - y) - z)
    tau * dy/dt = z + f

Second-order canonical system with the same constants, its phase ``x`` running from 0 to 1::

    tau * dv/dt = alpha_z * (beta_z * (1 - x) - v)
    tau * dx/dt = v

Forcing term with Gaussian basis functions psi_i(x) = exp(-h_i (x - c_i)^2)::

    f(x, v) = sum_i psi_i(x) w_i v / sum_i psi_i(x)

``beta_z = alpha_z / 4`` makes both systems critically damped, so that they share one rate
``omega = alpha_z / (2 tau)`` and the closed form ``x(t) = 1 - (1 + omega t) exp(-omega t)``,
``v(t) = tau * omega^2 * t * exp(-omega t)`` is used instead of integrating the phase.
``tau`` is chosen per segment so that the phase reaches ``PHASE_AT_END`` (0.99) at the segment's
last frame.

Scaling: none. Ijspeert et al. multiply f by (g - y0) so that a motion's shape scales with its
amplitude; fitting then divides by (g - y0), which blows up, or flips sign, for a channel that
starts and ends at the same value (the height z of every block move, which leaves and lands on
the table). Here f stays in the channel's own units: the weights w_i are in the channel's units
(metres for positions), a rollout to a new goal keeps the demonstrated deviation from the
spring's path in absolute terms, and the weight vectors of all segments live in one unit so that
the Euclidean distance between them (the paper's similarity) is meaningful.

A named variant, ``canonical="first-order"`` (as in pydmps and movement_primitives), replaces
the phase by the first-order system ``tau * dx/dt = -alpha_x * x``, x falling from 1 to
``FIRST_ORDER_PHASE_AT_END`` (0.01) over the motion, and gates the forcing term by x itself::

    f(x) = sum_i psi_i(x) w_i x / sum_i psi_i(x)

its basis centres again at evenly spaced times. The paper's second-order system stays the
default (the ``paper`` features).

Fitting follows Ijspeert, Nakanishi & Schaal (2002): z is integrated along the demonstration
(z driven by the demonstrated y), the target is ``f_target = tau * dy/dt - z`` and the weights are
the ridge-regularised least-squares fit of ``f`` to it, for all channels at once
(see :func:`fit_dmp` for why the ridge).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from motion.models.dmp._kernels import integrate_rollout, integrate_z_along
from motion.settings import CANONICAL_SYSTEMS, DMPSettings

ALPHA_Z = 25.0
BETA_Z = ALPHA_Z / 4.0
PHASE_AT_END = 0.99
MIN_FRAMES = 3  # the velocity and acceleration of a fit need three frames
SUBSTEPS = 10  # Euler sub-steps per sample interval, in fitting and rollout alike
RIDGE = DMPSettings.ridge  # default relative ridge penalty; see fit_dmp

FIRST_ORDER_PHASE_AT_END = 0.01

# omega * T at which x(T) = PHASE_AT_END: solves 1 - (1 + u) exp(-u) = PHASE_AT_END.
_U_END = brentq(lambda u: 1.0 - (1.0 + u) * np.exp(-u) - PHASE_AT_END, 0.1, 50.0)


@dataclass(frozen=True)
class DMP:
    """A fitted DMP of a C-channel motion.

    ``weights`` (C, n_basis) in the channel units; ``y0``, ``goal`` (C,); ``tau`` and
    ``duration`` in seconds; ``dt`` the sample interval of the demonstration in seconds;
    ``ridge`` the penalty the weights were fitted with.
    """

    weights: np.ndarray
    y0: np.ndarray
    goal: np.ndarray
    tau: float
    duration: float
    dt: float
    channels: tuple[str, ...] = ()
    ridge: float = 0.0
    canonical: str = "second-order"  # the phase system, one of CANONICAL_SYSTEMS

    @property
    def n_basis(self) -> int:
        return int(self.weights.shape[1])

    def fit_settings(self) -> dict:
        """The settings the DMP was fitted with (for logging)."""
        return {"n_basis": self.n_basis, "ridge": self.ridge, "canonical": self.canonical}

    @property
    def feature_vector(self) -> np.ndarray:
        """The stacked weights, channel by channel, shape (C * n_basis,)."""
        return self.weights.ravel()

    def to_dict(self) -> dict:
        """Plain numbers and lists (a library file's ``dmp``): weights, y0, goal, tau,
        duration, dt, ridge. The channel names and the phase system are the library's."""
        return {
            "weights": self.weights.tolist(),
            "y0": self.y0.tolist(),
            "goal": self.goal.tolist(),
            "tau": self.tau,
            "duration": self.duration,
            "dt": self.dt,
            "ridge": self.ridge,
        }

    @classmethod
    def from_dict(cls, data: dict, channels: tuple[str, ...] = ()) -> DMP:
        """The inverse of :meth:`to_dict` (KeyError, TypeError or ValueError when ``data``
        cannot be one)."""
        return cls(
            weights=np.asarray(data["weights"], dtype=float),
            y0=np.asarray(data["y0"], dtype=float),
            goal=np.asarray(data["goal"], dtype=float),
            tau=float(data["tau"]),
            duration=float(data["duration"]),
            dt=float(data["dt"]),
            channels=tuple(channels),
            ridge=float(data["ridge"]),
        )


def tau_for_duration(duration: float) -> float:
    """The tau (seconds) at which the canonical phase reaches PHASE_AT_END after ``duration``."""
    return ALPHA_Z * duration / (2.0 * _U_END)


def canonical_state(t: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Phase x and its scaled velocity v = tau dx/dt at times ``t`` (s); both shaped like t."""
    omega = ALPHA_Z / (2.0 * tau)
    decay = np.exp(-omega * t)
    x = 1.0 - (1.0 + omega * t) * decay
    v = tau * omega**2 * t * decay
    return x, v


def phase_and_gate(
    t: np.ndarray, tau: float, duration: float, canonical: str = "second-order"
) -> tuple[np.ndarray, np.ndarray]:
    """The phase x and the factor that gates the forcing term at times ``t`` (s) of a motion
    lasting ``duration`` s: (x, v) of :func:`canonical_state` for the paper's second-order
    system; for the first-order one x = exp(-alpha_x t / tau), with alpha_x such that x falls to
    FIRST_ORDER_PHASE_AT_END at ``duration``, gated by x itself."""
    if canonical == "second-order":
        return canonical_state(t, tau)
    if canonical == "first-order":
        x = np.exp(np.log(FIRST_ORDER_PHASE_AT_END) * np.asarray(t) / duration)
        return x, x
    raise ValueError(f"canonical must be one of {CANONICAL_SYSTEMS}, got {canonical!r}")


def basis_functions(n_basis: int, canonical: str = "second-order") -> tuple[np.ndarray, np.ndarray]:
    """Centres c (n_basis,) and widths h (n_basis,) of the Gaussian basis in phase x.

    The centres are the phase at evenly spaced times over the motion, so each basis function
    covers an equal share of the motion's duration; h = 1 / (gap to the next centre)^2.
    """
    if n_basis < 1:
        raise ValueError(f"n_basis must be >= 1, got {n_basis}")
    times = np.linspace(0.0, 1.0, n_basis)
    centres, _ = phase_and_gate(times, tau_for_duration(1.0), 1.0, canonical)
    if n_basis == 1:
        return centres, np.array([1.0])
    gaps = np.abs(np.diff(centres))  # the first-order phase falls
    gaps = np.append(gaps, gaps[-1])
    return centres, 1.0 / gaps**2


def _forcing_design(
    x: np.ndarray, gate: np.ndarray, n_basis: int, canonical: str = "second-order"
) -> np.ndarray:
    """Matrix (T, n_basis) with f = design @ w: psi_i(x) gate / sum_j psi_j(x)."""
    centres, widths = basis_functions(n_basis, canonical)
    psi = np.exp(-widths * (x[:, None] - centres) ** 2)
    return psi * (gate / np.maximum(psi.sum(axis=1), 1e-300))[:, None]


def fit_dmp(
    times: np.ndarray,
    positions: np.ndarray,
    n_basis: int = DMPSettings.n_basis,
    channels: tuple[str, ...] = (),
    ridge: float = RIDGE,
    canonical: str = DMPSettings.canonical,
) -> DMP:
    """Fit a DMP to a demonstration: ``positions`` (T, C) at ``times`` (T,) seconds, with the
    paper's second-order phase or the ``"first-order"`` one (see the module docstring).

    ``ridge`` is the Tikhonov penalty on the weights relative to the mean diagonal of the
    regression's Gram matrix. Near the start and end of a motion the canonical velocity v, which
    gates f, is almost 0, so the weights of the first and last basis functions are barely
    determined by the data and would otherwise chase tracking noise (tens of times its size).
    The default 0.1 keeps them tame and smooths the weights; it was chosen on the clustering
    results of docs/results.md, where it beat 1e-2 on LASA, LASA multi-models and NATOPS and
    tied on blocks. The price is reproduction error: median 4 % (blocks) and 10 % (LASA) of a
    motion's range, against 2 % and 6 % with 1e-2 (use ``ridge=1e-2`` or less for generation
    where that matters); 0 gives the plain least-squares fit.
    """
    if ridge < 0:
        raise ValueError(f"ridge must be >= 0, got {ridge}")
    positions = np.asarray(positions, dtype=float)
    if positions.ndim == 1:
        positions = positions[:, None]
    times = np.asarray(times, dtype=float) - float(times[0])
    if positions.shape[0] < 3:
        raise ValueError(f"a DMP needs at least {MIN_FRAMES} frames, got {positions.shape[0]}")
    duration = float(times[-1])
    tau = tau_for_duration(duration)
    y0, goal = positions[0].copy(), positions[-1].copy()

    velocity = np.gradient(positions, times, axis=0)
    z = _integrate_z_along(times, positions, goal, tau)
    f_target = tau * velocity - z  # (T, C)

    x, gate = phase_and_gate(times, tau, duration, canonical)
    design = _forcing_design(x, gate, n_basis, canonical)
    gram = design.T @ design
    penalty = ridge * np.trace(gram) / n_basis
    weights = np.linalg.solve(gram + penalty * np.eye(n_basis), design.T @ f_target).T
    dt = float(np.median(np.diff(times)))
    return DMP(weights, y0, goal, tau, duration, dt, tuple(channels), ridge, canonical)


def _integrate_z_along(
    times: np.ndarray, positions: np.ndarray, goal: np.ndarray, tau: float
) -> np.ndarray:
    """z at each frame (T, C), integrating its equation with y = the demonstration, z(0) = 0
    (``SUBSTEPS`` Euler steps per frame interval, y linearly interpolated between frames)."""
    return integrate_z_along(
        np.ascontiguousarray(times, dtype=float),
        np.ascontiguousarray(positions, dtype=float),
        np.ascontiguousarray(goal, dtype=float),
        float(tau),
        ALPHA_Z,
        BETA_Z,
        SUBSTEPS,
    )


def rollout(
    dmp: DMP,
    y0: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    tau: float | None = None,
    dt: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the DMP from ``y0`` towards ``goal`` with time constant ``tau``.

    Defaults are the fitted values. The motion lasts ``duration * tau / dmp.tau`` seconds,
    sampled every ``dt`` seconds (default: the demonstration's). Returns times (T,) and
    positions (T, C).
    """
    y0 = dmp.y0 if y0 is None else np.asarray(y0, dtype=float)
    goal = dmp.goal if goal is None else np.asarray(goal, dtype=float)
    tau = dmp.tau if tau is None else float(tau)
    dt = dmp.dt if dt is None else float(dt)
    if tau <= 0 or dt <= 0:
        raise ValueError("tau and dt must be positive")
    duration = dmp.duration * tau / dmp.tau
    n_frames = int(round(duration / dt)) + 1
    times = np.linspace(0.0, duration, n_frames)

    h = (times[1] - times[0]) / SUBSTEPS if n_frames > 1 else 0.0
    # f depends on the phase only: evaluate it at every Euler sub-step at once
    step_times = (times[:-1, None] + h * np.arange(SUBSTEPS)[None, :]).ravel()
    x, gate = phase_and_gate(step_times, tau, duration, dmp.canonical)
    forcing = _forcing_design(x, gate, dmp.n_basis, dmp.canonical) @ dmp.weights.T
    positions = integrate_rollout(
        np.ascontiguousarray(forcing).reshape(-1, len(y0)),
        y0.astype(float).copy(),
        goal.astype(float),
        tau,
        h,
        ALPHA_Z,
        BETA_Z,
        SUBSTEPS,
    )
    return times, positions


def feature_matrix(dmps: list[DMP]) -> np.ndarray:
    """The paper's features: each DMP's stacked weights, one row per DMP, (n, C * n_basis)."""
    return np.stack([dmp.feature_vector for dmp in dmps])


def reproduction_error(model: DMP, positions: np.ndarray) -> float:
    """Largest absolute difference (channel units) between the rollout of ``model`` and the
    demonstration ``positions`` (T, C) it was fitted to, over the frames both have."""
    _, reproduced = rollout(model)
    n = min(len(reproduced), len(positions))
    return float(np.max(np.abs(reproduced[:n] - positions[:n])))
