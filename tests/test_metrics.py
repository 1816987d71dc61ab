"""Metrics on signals whose answers are known in closed form."""

import numpy as np
import pytest

from ppcr_jax.analysis import metrics


def test_first_peak_of_two_bumps():
    t = np.linspace(0, 2, 2001)
    f = 3 * np.exp(-(((t - 0.5) / 0.05) ** 2)) + 5 * np.exp(-(((t - 1.5) / 0.05) ** 2))
    pk, tp = metrics.first_peak(f, t)
    assert pk == pytest.approx(3.0, rel=1e-6) and tp == pytest.approx(0.5, abs=1e-3)


def test_first_peak_of_monotone_signal_is_its_max():
    t = np.linspace(0, 1, 101)
    assert metrics.first_peak(t * 2, t) == (2.0, 1.0)


def test_return_time():
    t = np.linspace(0, 3, 3001)
    xi = np.zeros((t.size, 3))
    xi[(t >= 1.0) & (t < 1.7), 1] = 5.0  # out of the funnel from 1.0 s to 1.7 s
    assert metrics.return_time(xi, t, t_off=1.2) == pytest.approx(0.5, abs=1.5e-3)
    assert metrics.return_time(xi, t, t_off=2.0) == 0.0
    xi[-1, 0] = 2.0
    assert metrics.return_time(xi, t, t_off=2.0) == float("inf")


def test_threshold_bracket_and_bisection_find_a_known_step():
    true = 12.34  # max|ξ| = F/true below the threshold, jumps to 10 above it
    fn = lambda f: np.where(np.asarray(f) < true, np.asarray(f) / true, 10.0)  # noqa: E731
    forces = np.arange(5.0, 61.0)
    lo, hi = metrics.threshold_from_grid(forces, fn(forces))
    assert (lo, hi) == (12.0, 13.0)
    for batch in (1, 7):
        lo2, hi2, n = metrics.bisect_threshold(fn, lo, hi, batch=batch, tol=0.01)
        assert lo2 <= true < hi2 and hi2 - lo2 <= 0.01 and n > 0
    assert metrics.threshold_from_grid(forces, np.zeros_like(forces)) == (60.0, float("inf"))


def test_max_abs_on_axis_ignores_samples_before_onset():
    t = np.array([0.0, 1.0, 2.0])
    x = np.array([[9.0, 0, 0], [1.0, 5.0, 0], [-2.0, 0, 0]])
    assert float(metrics.max_abs_on_axis(x, t, np.array([1.0, 0, 0]), 0.5)) == 2.0
    assert float(metrics.max_abs_on_axis(x, t, np.array([0.0, 1.0, 0]), 0.5)) == 5.0
