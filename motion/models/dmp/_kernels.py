"""Compiled (numba) Euler loops of the DMP transformation system, for fitting and rollout.

Both loops do, scalar by scalar, exactly the arithmetic of the equations in
:mod:`motion.models.dmp.primitive` (no fastmath), so a compiled fit gives the same weights as the
plain Python loop it replaces.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def integrate_z_along(  # pragma: no cover - compiled
    times, positions, goal, tau, alpha_z, beta_z, substeps
):
    """z (T, C) along a demonstration: tau dz/dt = alpha_z (beta_z (g - y) - z), z(0) = 0,
    with y the demonstration ``positions`` (T, C) at ``times`` (T,) linearly interpolated
    between frames, ``substeps`` Euler steps per frame interval."""
    n_frames, n_channels = positions.shape
    z = np.zeros((n_frames, n_channels))
    state = np.zeros(n_channels)
    for k in range(n_frames - 1):
        h = (times[k + 1] - times[k]) / substeps
        rate = h / tau * alpha_z
        for s in range(substeps):
            fraction = s / substeps
            for c in range(n_channels):
                y = positions[k, c] + (positions[k + 1, c] - positions[k, c]) * fraction
                state[c] = state[c] + rate * (beta_z * (goal[c] - y) - state[c])
        for c in range(n_channels):
            z[k + 1, c] = state[c]
    return z


@numba.njit(cache=True)
def integrate_rollout(  # pragma: no cover - compiled
    forcing, y0, goal, tau, h, alpha_z, beta_z, substeps
):
    """Positions (T, C) of the transformation system from ``y0`` (z = 0) towards ``goal``.

    ``forcing`` ((T - 1) * substeps, C) is f at every Euler sub-step (f depends on the phase
    only, so it is computed beforehand); ``h`` the sub-step in seconds.
    """
    n_steps, n_channels = forcing.shape
    n_frames = n_steps // substeps + 1
    positions = np.empty((n_frames, n_channels))
    y = y0.copy()
    z = np.zeros(n_channels)
    for c in range(n_channels):
        positions[0, c] = y[c]
    for k in range(n_frames - 1):
        for s in range(substeps):
            step = k * substeps + s
            for c in range(n_channels):
                z_next = z[c] + h / tau * alpha_z * (beta_z * (goal[c] - y[c]) - z[c])
                y[c] = y[c] + h / tau * (z[c] + forcing[step, c])
                z[c] = z_next
        for c in range(n_channels):
            positions[k + 1, c] = y[c]
    return positions
