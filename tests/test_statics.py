"""Statics: force densities (Eq. A.2), rest lengths, equilibrium (Eq. 3.2) and prestress."""

import math

import numpy as np
import pytest

from structures import statics as st
from structures.model import Structure, StructureError

SQUARE = [[-1, 0], [0, -1], [1, 0], [0, 1]]  # Secs. 2.8 and 2.9


def thesis_tbar(**kw):
    kw.setdefault("rest_length", math.sqrt(2) / 2)
    return Structure.build(SQUARE, [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3), (3, 0)], stiffness=100, **kw)


def thesis_dbar(**kw):
    return Structure.build(SQUARE, [(3, 0), (0, 1), (1, 2), (2, 3)], [(1, 3), (0, 2)], stiffness=100,
                           rest_length=1.0, **kw)


def test_tbar_force_densities_and_equilibrium():
    s = thesis_tbar()
    gamma = st.force_densities(s)
    np.testing.assert_allclose(gamma, 50.0, rtol=0, atol=1e-12)  # 100 (1 - (sqrt2/2)/sqrt2)
    assert st.equilibrium_residual(s) < 1e-12
    lam, res = st.bar_force_densities(s)
    np.testing.assert_allclose(lam, 50.0, atol=1e-12)  # both bars compressed, 100 N over 2 m
    assert res < 1e-12


def test_perturbed_tbar_is_not_in_equilibrium():
    s = thesis_tbar().with_nodes([[-1, 0], [-0.5, -1], [1, 0], [-0.5, 1]])
    gamma = st.force_densities(s)
    # Sec. 2.8: t_left = 100 (sqrt(1.25) - sqrt2/2), t_right = 100 (sqrt(3.25) - sqrt2/2)
    t_left, t_right = 100 * (math.sqrt(1.25) - math.sqrt(2) / 2), 100 * (math.sqrt(3.25) - math.sqrt(2) / 2)
    np.testing.assert_allclose(gamma * s.string_lengths, [t_left, t_right, t_right, t_left], atol=1e-12)
    res = st.equilibrium_residual(s)
    assert 10.0 < res < 200.0  # tens of newtons out of balance
    assert res == pytest.approx(72.787936, abs=1e-5)


def test_force_densities_slack_damping_and_state_arguments():
    s = thesis_tbar(damping=2.0)
    N = np.array(s.N)
    N[0, 0] = -0.6  # n1 moved right: strings 0 and 3 (length sqrt(1.36) > sqrt2/2) stay taut
    Nd = np.zeros((3, 4))
    Nd[0, 1] = 1.0  # n2 moving right at 1 m/s
    g = st.force_densities(s, N, Nd)
    S = N @ s.Cs.T
    Sd = Nd @ s.Cs.T
    L = np.linalg.norm(S, axis=0)
    expected = 100 * (1 - s.rest_length / L) + 2.0 * np.sum(S * Sd, axis=0) / L**2  # Eq. A.2
    np.testing.assert_allclose(g, expected, atol=1e-12)
    slack = thesis_tbar(rest_length=2.0)  # rest length > length: no tension
    np.testing.assert_array_equal(st.force_densities(slack), 0.0)
    with pytest.raises(StructureError, match="Nd"):
        st.force_densities(s, N, np.zeros((2, 4)))


def test_dbar_in_equilibrium():
    s = thesis_dbar()
    np.testing.assert_allclose(st.force_densities(s) * s.string_lengths, 100.0, atol=1e-12)  # t = 100 N
    assert st.equilibrium_residual(s) < 1e-12


def test_rest_length_round_trip():
    s = thesis_tbar().with_nodes([[-1.2, 0.1], [0.2, -1], [0.9, 0], [0, 1.3]])
    gamma = np.array([3.0, 10.0, 0.0, 42.5])
    rho = st.rest_lengths_from_gamma(s, gamma)
    np.testing.assert_allclose(rho, s.string_lengths * (1 - gamma / 100), atol=1e-15)
    np.testing.assert_allclose(st.force_densities(s.replace(rest_length=rho)), gamma, atol=1e-12)


@pytest.mark.parametrize("gamma, k, match", [
    ([0, 100.0, 0, 0], 100.0, r"strings\[1\]"),  # gamma = k: rest length 0
    ([0, 0, 150.0, 0], 100.0, r"strings\[2\]"),
    ([0, 0, 0, -1.0], 100.0, r"strings\[3\].*negative"),
    ([5.0, 0, 0, 0], 0.0, r"strings\[0\].*zero stiffness"),
])
def test_rest_length_errors_name_the_string(gamma, k, match):
    s = thesis_tbar().replace(stiffness=np.full(4, k))
    with pytest.raises(StructureError, match=match):
        st.rest_lengths_from_gamma(s, gamma)


def test_prestress_tbar_is_symmetric():
    p = st.prestress(thesis_tbar(), gamma_min=2.0)
    assert p.all_taut and p.slack == ()
    np.testing.assert_allclose(p.gamma, 2.0, atol=1e-9)  # the smallest: every string at gamma_min
    assert np.ptp(p.gamma) < 1e-9
    assert p.residual < 1e-9
    np.testing.assert_allclose(p.lam, 2.0, atol=1e-9)
    np.testing.assert_allclose(p.rho, math.sqrt(2) * (1 - 2.0 / 100), atol=1e-12)
    s = st.prestressed(thesis_tbar(), gamma_min=2.0)
    assert st.equilibrium_residual(s) < 1e-9
    assert s.meta["prestress"]["all_taut"] is True


def test_prestress_perturbed_tbar_unequal_but_taut():
    s = thesis_tbar().with_nodes([[-1, 0], [-0.5, -1], [1, 0], [-0.5, 1]])
    p = st.prestress(s, gamma_min=1.0)
    assert p.all_taut and p.residual < 1e-9
    assert p.gamma.min() >= 1.0 - 1e-9
    np.testing.assert_allclose(p.gamma[[1, 2]], 1.0, atol=1e-8)  # the long right strings sit at the bound
    np.testing.assert_allclose(p.gamma[[0, 3]], 3.0, atol=1e-8)  # x balance of the vertical bar: 0.5 g_l = 1.5 g_r


def test_prestress_falls_back_when_a_string_must_be_slack():
    # The T-bar plus an anchor pinned below n2: the anchor string would pull the free T-bar off balance.
    N = SQUARE + [[0, -3]]
    s = Structure.build(N, [(0, 2), (1, 3)], [(0, 1), (1, 2), (2, 3), (3, 0), (1, 4)], pinned=[4])
    p = st.prestress(s, gamma_min=1.0)
    assert not p.all_taut
    assert p.slack == (4,)
    assert p.gamma.sum() == pytest.approx(5.0, abs=1e-8)
    np.testing.assert_allclose(p.gamma[:4], 1.25, atol=1e-8)
    assert p.residual < 1e-9
    assert "strings[4]" in p.message
    # asking only the T-bar's own strings to be taut succeeds
    q = st.prestress(s, gamma_min=1.0, strings=[0, 1, 2, 3])
    assert q.all_taut and q.gamma[4] < 1e-9 and q.gamma[:4].min() >= 1 - 1e-9


def test_prestress_raises_without_self_stress():
    # a bar with a string "tent" over it: the apex is pulled down by both strings, only gamma = 0 balances
    N = np.array([[0.0, 1.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])  # (3, n): 3 points of 2D would be misread
    s = Structure.build(N, [(0, 1)], [(0, 2), (2, 1)], node_mass=[0, 0, 1])
    with pytest.raises(StructureError, match="^prestress: "):
        st.prestress(s)
    with pytest.raises(StructureError, match="gamma_min"):
        st.prestress(thesis_tbar(), gamma_min=0.0)


def test_external_load_and_pins():
    # D-bar with n1 pinned and n3 pulled away from n1 by 10 N (a load through the pin: no moment about n1).
    s = thesis_dbar(pinned=[0])
    W = np.zeros((3, 4))
    W[0, 2] = 10.0
    assert st.equilibrium_residual(s, W=W) > 1.0
    p = st.prestress(s, gamma_min=1.0, W=W)
    assert p.residual < 1e-8 and p.all_taut
    assert st.equilibrium_residual(s.replace(rest_length=p.rho), W=W) < 1e-8
    # pinned-node columns are ignored: loading a pinned node changes nothing
    W2 = np.zeros((3, 4))
    W2[:, 0] = [5.0, -7.0, 1.0]
    assert st.equilibrium_residual(s, W=W2) < 1e-12
