"""DMPs: the closed-form canonical system against its ODE, the rollout against an independent
integration of eqs. (1)-(3), reproduction of demonstrations, zero-amplitude channels and
generalisation to new goals and time constants."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from motion.models.dmp.primitive import (
    ALPHA_Z,
    BETA_Z,
    PHASE_AT_END,
    RIDGE,
    basis_functions,
    canonical_state,
    feature_matrix,
    fit_dmp,
    rollout,
    tau_for_duration,
)


def minimum_jerk_move(duration=1.5, fps=30.0, start=(-0.3, 0.0), goal=(0.0, 0.0), lift=0.12):
    t = np.arange(0, duration + 1e-9, 1 / fps)
    s = t / duration
    progress = 10 * s**3 - 15 * s**4 + 6 * s**5
    y = start[0] + (goal[0] - start[0]) * progress
    z = start[1] + (goal[1] - start[1]) * progress + lift * np.sin(np.pi * s) ** 2
    return t, np.column_stack([y, z])


def test_canonical_closed_form_solves_the_second_order_system():
    tau = 0.8

    def canonical(t, state):
        x, v = state
        return [v / tau, ALPHA_Z * (BETA_Z * (1 - x) - v) / tau]

    t = np.linspace(0, 1.2, 50)
    numeric = solve_ivp(canonical, (0, 1.2), [0.0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12)
    x, v = canonical_state(t, tau)
    assert np.allclose(numeric.y[0], x, atol=1e-7)
    assert np.allclose(numeric.y[1], v, atol=1e-6)
    x_end, _ = canonical_state(np.array([2.0]), tau_for_duration(2.0))
    assert x_end[0] == pytest.approx(PHASE_AT_END)


def integrate_reference(dmp, times, phase_and_gate_at, centres, widths) -> np.ndarray:
    """The transformation system (eqs. 1-2) with f = sum psi_i(x) w_i gate / sum psi,
    integrated by scipy; ``phase_and_gate_at(time)`` gives (x, gate) at one time."""

    def system(time, state):
        y, z = state[:2], state[2:]
        x, gate = phase_and_gate_at(time)
        psi = np.exp(-widths * (x - centres) ** 2)
        f = dmp.weights @ psi * gate / psi.sum()
        dz = ALPHA_Z * (BETA_Z * (dmp.goal - y) - z) / dmp.tau
        dy = (z + f) / dmp.tau
        return np.concatenate([dy, dz])

    state0 = np.concatenate([dmp.y0, np.zeros(2)])
    solved = solve_ivp(system, (0, times[-1]), state0, t_eval=times, rtol=1e-9, atol=1e-11)
    return solved.y[:2].T


def test_rollout_matches_an_independent_integration_of_the_equations():
    t, demo = minimum_jerk_move()
    dmp = fit_dmp(t, demo, n_basis=10)
    centres, widths = basis_functions(10)

    def second_order(time):  # eq. (3), the closed form checked above
        x, v = canonical_state(np.array([time]), dmp.tau)
        return x[0], v[0]

    times, ours = rollout(dmp)
    reference = integrate_reference(dmp, times, second_order, centres, widths)
    assert np.max(np.abs(reference - ours)) < 2e-3  # Euler with 10 sub-steps


@pytest.mark.parametrize(
    "n_basis, ridge, bound", [(10, 0.0, 2e-3), (20, 0.0, 1e-3), (10, 1e-2, 1.5e-2), (10, 0.1, 3e-2)]
)
def test_rollout_reproduces_the_demonstration(n_basis, ridge, bound):
    t, demo = minimum_jerk_move()
    dmp = fit_dmp(t, demo, n_basis=n_basis, ridge=ridge)
    times, positions = rollout(dmp)
    assert len(times) == len(t)
    assert np.max(np.abs(positions - demo)) < bound  # metres, on a 0.3 m move


@pytest.mark.parametrize("ridge, share", [(1e-2, 0.04), (RIDGE, 0.07)])
def test_blocks_segments_are_reproduced(blocks, ridge, share):
    """Within ``share`` of the motion's extent: the ridge trades reproduction for smoothness."""
    from motion.data.segmentation import SegmentationSettings, segment_dataset

    d = blocks.defaults
    settings = SegmentationSettings(d["threshold"], d["window"], d["min_length"], d["pad"])
    for segment in segment_dataset(blocks, settings):
        dmp = fit_dmp(segment.times, segment.values, n_basis=10, ridge=ridge)
        _, positions = rollout(dmp)
        extent = np.ptp(segment.values, axis=0).max()
        assert np.max(np.abs(positions - segment.values)) < share * extent


def test_channel_that_returns_to_its_start_has_tame_weights():
    # z leaves the table and lands at the same height: g - y0 = 0 exactly.
    t, demo = minimum_jerk_move(lift=0.12)
    demo[-1, 1] = demo[0, 1]
    dmp = fit_dmp(t, demo, n_basis=10)
    assert np.all(np.isfinite(dmp.weights))
    assert np.max(np.abs(dmp.weights[1])) < 5.0  # metres; an amplitude division gives inf
    _, positions = rollout(dmp)
    # 12 cm lift: the default ridge's smoothing costs about 1.6 cm of reproduction here
    assert np.max(np.abs(positions[:, 1] - demo[:, 1])) < 0.02
    # and a twice as high lift gives (about) twice the weights: linear in the motion
    double = fit_dmp(t, np.column_stack([demo[:, 0], 2 * demo[:, 1]]), n_basis=10)
    assert np.allclose(double.weights[1], 2 * dmp.weights[1], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("ridge, at_goal", [(1e-2, 0.01), (RIDGE, 0.02)])
def test_rollout_to_new_goal_and_time_constant(ridge, at_goal):
    t, demo = minimum_jerk_move()
    dmp = fit_dmp(t, demo, n_basis=10, ridge=ridge)
    new_goal = np.array([0.2, 0.05])
    _, moved = rollout(dmp, y0=np.array([-0.1, 0.0]), goal=new_goal)
    assert moved[0].tolist() == [-0.1, 0.0]
    # Within 1-2 cm at t = T: the forcing term (absolute units, no amplitude scaling) still
    # acts while the phase approaches 1, and the spring has covered 99 % of the way; the
    # stronger ridge's smoother weights cancel less of the residual forcing.
    assert np.allclose(moved[-1], new_goal, atol=at_goal)
    slow_times, slow = rollout(dmp, tau=2 * dmp.tau)
    assert slow_times[-1] == pytest.approx(2 * t[-1], rel=1e-6)
    # the same path, twice as slow: compare at matching phases
    assert np.max(np.abs(slow[::2][: len(demo)] - rollout(dmp)[1])) < 0.01


def test_feature_matrix_stacks_weights_channel_by_channel():
    t, demo = minimum_jerk_move()
    dmp = fit_dmp(t, demo, n_basis=7)
    features = feature_matrix([dmp, dmp])
    assert features.shape == (2, 14)
    assert np.array_equal(features[0, :7], dmp.weights[0])


def test_fit_rejects_bad_input():
    with pytest.raises(ValueError, match="at least 3 frames"):
        fit_dmp(np.array([0.0, 0.1]), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="ridge"):
        fit_dmp(np.arange(5.0), np.zeros((5, 1)), ridge=-1)


def test_reproduction_error_is_the_largest_deviation_of_the_rollout():
    from motion.models.dmp.primitive import reproduction_error

    t = np.linspace(0.0, 1.0, 60)
    positions = np.stack([np.sin(3 * t), t**2], axis=1)
    model = fit_dmp(t, positions)
    _, reproduced = rollout(model)
    expected = np.abs(reproduced[: len(t)] - positions).max()
    assert reproduction_error(model, positions) == pytest.approx(expected)
    shifted = positions + np.array([0.0, 0.5])  # a demonstration the model was not fitted to
    assert reproduction_error(model, shifted) > reproduction_error(model, positions) + 0.4


def test_the_first_order_phase_solves_its_system_and_gates_f_by_x():
    """tau dx/dt = -alpha_x x, from 1 down to FIRST_ORDER_PHASE_AT_END at the motion's end."""
    from motion.models.dmp.primitive import FIRST_ORDER_PHASE_AT_END, phase_and_gate

    duration = 1.5
    tau = tau_for_duration(duration)
    alpha_x = -np.log(FIRST_ORDER_PHASE_AT_END) * tau / duration
    t = np.linspace(0, duration, 40)
    numeric = solve_ivp(
        lambda time, x: -alpha_x * x / tau, (0, duration), [1.0], t_eval=t, rtol=1e-10
    )
    x, gate = phase_and_gate(t, tau, duration, "first-order")
    assert np.allclose(numeric.y[0], x, atol=1e-7)
    assert np.array_equal(gate, x)
    assert x[-1] == pytest.approx(FIRST_ORDER_PHASE_AT_END)
    with pytest.raises(ValueError, match="canonical must be one of"):
        phase_and_gate(t, tau, duration, "third-order")


def test_a_first_order_dmp_rolls_out_as_its_equations_say_and_reproduces_the_move():
    from motion.models.dmp.primitive import phase_and_gate

    t, demo = minimum_jerk_move()
    dmp = fit_dmp(t, demo, n_basis=10, ridge=0.0, canonical="first-order")
    assert dmp.canonical == "first-order" and dmp.fit_settings()["canonical"] == "first-order"
    centres, widths = basis_functions(10, "first-order")
    assert np.all(np.diff(centres) < 0)  # the phase falls: centres from 1 towards 0.01

    def first_order(time):  # checked against its ODE above; f gated by x itself
        x, _ = phase_and_gate(np.array([time]), dmp.tau, dmp.duration, "first-order")
        return x[0], x[0]

    times, ours = rollout(dmp)
    reference = integrate_reference(dmp, times, first_order, centres, widths)
    assert np.max(np.abs(reference - ours)) < 2e-3  # Euler with 10 sub-steps
    assert np.max(np.abs(ours - demo)) < 5e-3  # metres, on a 0.3 m move
