"""The plain-float controller maths equals the numpy maths it replaced (tests/control/
numpy_reference.py) to within rounding: on random states, every output of one step agrees to
a relative 1e-12 (measured: a few 1e-16 for one step; the 300-s paper run's traces differ by
at most 4e-11 relative, in omega, after 30,000 closed-loop steps)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dphil.control.backstepping import Backstepping
from dphil.control.observer import NnObserver, RbfNetwork
from dphil.model.ship import rotation
from dphil.model.thrusters import Allocation
from dphil.nodes.controller import ControllerNode
from dphil.scenario import load_scenario
from tests.control import numpy_reference as ref
from tests.support.examples import examples

SC = load_scenario("paper")
MASS = SC.ship.mass_matrix()
RTOL = 1e-12


def close(new, old, scale=None):
    """Equal to a relative RTOL of the larger magnitude of the two (per array)."""
    new, old = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    tol = RTOL * max(np.max(np.abs(old)), np.max(np.abs(new)), scale or 0.0, 1e-300)
    return np.all(np.abs(new - old) <= tol)


def vec(lo, hi, n=3):
    return st.lists(st.floats(lo, hi), min_size=n, max_size=n)


nu_st = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.8, 0.8))
eta_st = st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(-math.pi, 2 * math.pi))
force_st = st.tuples(st.floats(-4e5, 4e5), st.floats(-4e5, 4e5), st.floats(-6e6, 6e6))


@given(nu_st)
def test_rbf_basis_eq11(x):
    new, old = RbfNetwork(SC.observer), ref.RbfNetwork(SC.observer)
    assert np.allclose(new.basis(x), old.basis(np.array(x)), rtol=1e-13, atol=0.0)


@given(nu_st, vec(-0.5, 0.5), st.integers(0, 2**32 - 1), st.integers(1, 50))
@settings(max_examples=examples(60))
def test_weight_law_eq22_and_output_eq10(x, v_e, seed, steps):
    new, old = RbfNetwork(SC.observer), ref.RbfNetwork(SC.observer)
    w = np.random.default_rng(seed).uniform(-0.2, 0.2, (SC.observer.nodes, 3))
    new.w, old.w = w, w.copy()
    for _ in range(steps):
        s_new, s_old = new.basis(x), old.basis(np.array(x))
        wts, norms = new.products()
        assert close(wts, old.output(s_old))
        assert close(norms, np.linalg.norm(old.w, axis=0))
        assert close(new.output(s_new), old.output(s_old))
        new.update(s_new, v_e, 0.01)
        old.update(s_old, np.array(v_e), 0.01)
        assert close(new.w, old.w)
        assert close(new.norms(), np.linalg.norm(old.w, axis=0))


@given(eta_st, eta_st, nu_st, force_st, force_st)
def test_observer_step_eq12(eta, eta_hat, nu_hat, tau, f_nn):
    new = NnObserver(SC.observer, MASS, eta_hat)
    old = ref.NnObserver(SC.observer, MASS, np.array(eta_hat))
    new.nu_hat, old.nu_hat = nu_hat, np.array(nu_hat)
    e = np.array(eta)
    new.step(eta, math.cos(eta[2]), math.sin(eta[2]), tau, f_nn, 0.01)
    old.step(e, rotation(eta[2]), np.array(tau), np.array(f_nn), 0.01)
    assert close(new.eta_hat, old.eta_hat)
    assert close(new.nu_hat, old.nu_hat)
    assert close(new.nn_force(new.nn.basis(nu_hat)), old.nn_force(old.nn.basis(old.nu_hat)))


@given(eta_st, eta_st, nu_st, force_st, vec(-1, 1), vec(0.3, 3.0, 7),
       st.sampled_from([0.0, 0.3]), st.sampled_from([0.0, 1e-3]))
def test_backstepping_step_eq16_to_33(eta, eta_d, nu_hat, f_nn, beta1, lam, vmax, k_c):
    from dataclasses import replace

    p = replace(SC.controller, max_speed_mps=vmax, k_c_per_s2=(k_c, k_c, 2 * k_c))
    alloc = Allocation(SC.thrusters)
    new = Backstepping(p, MASS, alloc, eta_d, eta)
    old = ref.Backstepping(p, MASS, alloc, np.array(eta_d), np.array(eta))
    assert close(new.beta1, old.beta1)
    new.beta1, old.beta1 = tuple(beta1), np.array(beta1)
    new.lam, old.lam = tuple(lam), np.array(lam)
    e = np.array(eta)
    a_new = new.step(eta, (math.cos(eta[2]), math.sin(eta[2])), nu_hat, f_nn, 0.01)
    a_old = old.step(e, rotation(eta[2]).T, np.array(nu_hat), np.array(f_nn), 0.01)
    for x, y in zip(a_new, a_old):  # alpha_2, v_e, omega
        assert close(x, y)
    assert close(new.lam, old.lam)
    assert close(new.beta1, old.beta1)


@given(force_st, st.lists(st.booleans(), min_size=6, max_size=6))
def test_allocation_eq32(tau, enabled):
    alloc = Allocation(SC.thrusters, tuple(enabled))
    assert close(alloc.desired(tau), ref.desired(alloc, np.array(tau)))


@given(st.lists(st.floats(-3, 3), min_size=7, max_size=7))
def test_channel_signals_eq9(omega):
    sig, law = ControllerNode.channel_signals(omega)
    sig_old, law_old = ref.channel_signals(np.array(omega))
    assert sig == tuple(sig_old.tolist()) and law == tuple(law_old.tolist())


@given(nu_st, vec(-0.5, 0.5), st.sampled_from([0.01, 0.3]))
@settings(max_examples=10)
def test_weight_law_over_a_long_run_and_the_rescaling(x, v_e, dt):
    """W-hat = c V: c is folded into V before it underflows (here after ~2,300 steps at
    0.3 s); the weights stay equal to the direct Euler steps of eq. (22)."""
    new, old = RbfNetwork(SC.observer), ref.RbfNetwork(SC.observer)
    for k in range(3000):
        xk = (x[0] * math.cos(k / 50), x[1], x[2] * math.sin(k / 70))
        v = (v_e[0] * math.sin(k / 30), v_e[1], v_e[2] * math.cos(k / 40))
        new.update(new.basis(xk), v, dt)
        old.update(old.basis(np.array(xk)), np.array(v), dt)
    assert np.allclose(new.w, old.w, rtol=1e-9, atol=1e-12 * np.abs(old.w).max())
    assert close(new.products()[1], np.linalg.norm(old.w, axis=0), scale=1e-3)
