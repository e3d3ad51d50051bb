"""Motion primitives: the closed-form unicycle integration against a numerical ODE solution."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from operators.common.geometry import wrap_angle
from operators.planner.primitives import PrimitiveSet, integrate


def _ode(state, v, w, t):
    sol = solve_ivp(lambda _t, s: [v * math.cos(s[2]), v * math.sin(s[2]), w], (0.0, t), state,
                    rtol=1e-11, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize("v,w", [(0.5, 0.0), (0.5, 1.0), (0.3, -0.7), (0.0, 1.0), (-0.2, 0.4), (0.5, 1e-10)])
def test_closed_form_matches_ode(v, w):
    rng = np.random.default_rng(0)
    for _ in range(5):
        s0 = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi)])
        t = rng.uniform(0.1, 3.0)
        np.testing.assert_allclose(integrate(s0, v, w, t), _ode(s0, v, w, t), atol=1e-8)


def test_composition_and_arc_geometry():
    s0 = np.array([1.0, 2.0, 0.3])
    a = integrate(integrate(s0, 0.4, 0.8, 0.7), 0.4, 0.8, 1.1)
    np.testing.assert_allclose(a, integrate(s0, 0.4, 0.8, 1.8), atol=1e-12)
    # constant (v, w) runs on a circle of radius v/w around a fixed centre
    v, w = 0.5, 0.5
    c = s0[:2] + (v / w) * np.array([-math.sin(s0[2]), math.cos(s0[2])])
    for t in np.linspace(0, 6, 13):
        p = integrate(s0, v, w, t)
        assert abs(np.linalg.norm(p[:2] - c) - v / w) < 1e-12


def test_primitive_set_spans_limits_and_costs():
    ps = PrimitiveSet.grid(v_max=0.5, w_max=1.0, n_v=3, n_w=5, dt=1.0, lam=2.0)
    v, w = ps.controls[:, 0], ps.controls[:, 1]
    assert v.max() == 0.5 and v.min() == 0.0 and w.max() == 1.0 and w.min() == -1.0
    assert not np.any((v == 0) & (w == 0))                      # no standing still
    assert len(ps.controls) == 3 * 5 - 1
    np.testing.assert_allclose(ps.cost, 2.0 * 1.0 + (v ** 2 + w ** 2) * 1.0)
    assert ps.sample_t[-1] == pytest.approx(1.0)


def test_apply_moves_primitives_exactly():
    ps = PrimitiveSet.grid(v_max=0.6, w_max=0.9, n_v=4, n_w=7, dt=0.8, lam=1.0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        s = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)])
        samples = ps.apply(s)                                   # K×S×3
        for k, (v, w) in enumerate(ps.controls):
            expect = integrate(s, v, w, ps.sample_t)
            np.testing.assert_allclose(samples[k], expect, atol=1e-12)


def test_wrap_angle_and_bad_input():
    assert abs(float(wrap_angle(3 * math.pi)) + math.pi) < 1e-12 or abs(float(wrap_angle(3 * math.pi)) - math.pi) < 1e-12
    with pytest.raises(ValueError):
        PrimitiveSet.grid(v_max=0.0, w_max=1.0, n_v=3, n_w=3, dt=1.0, lam=1.0)
    with pytest.raises(ValueError):
        PrimitiveSet.grid(v_max=1.0, w_max=1.0, n_v=1, n_w=3, dt=1.0, lam=1.0)
