"""Checks of the independent static reference solution (tmem.analytic.exact_static) that
other tests use to verify the moving-element solver at rest (ladder rung 2)."""

from __future__ import annotations

import numpy as np
import pytest

from tmem.analytic.exact_static import static_solution, timoshenko_beam_stiffness
from tmem.model import Rail, Track
from tmem.analytic.winkler import steady_state_deflection

from test_winkler_analytic import EI  # noqa: E402  (the Table 3 rail)
from test_winkler_analytic import TABLE3_RAIL as RAIL  # noqa: E402
TABLE3 = Track(
    "ballasted", RAIL, 0.6, k1=120e6, c1=7.5e4, m_s=130.0, k2=180e6, c2=5.88e4, m_b=460.0,
    k3=120e6, c3=3.12e4, k_bs=78e6, c_bs=8e4,
)  # fmt: skip
TABLE1 = Track(
    "sleeper_spring",
    Rail(rho_A=60.3665, EI=6.4155e6, kappa_GA=0.4 * 6.2289e9, rho_I=0.24),
    0.6,
    k1=3.5e8,
    m_s=162.0,
    k2=50e6,
)
P = 1.0e5  # [N]


# --- the element ------------------------------------------------------------------------------


@pytest.mark.parametrize("length", [0.05, 0.3, 0.6, 5.0])
def test_element_cantilever_tip_is_exact(length):
    """Clamped at node 1, tip load P at node 2: tip deflection P l^3/(3 EI) + P l / kGA and
    tip rotation P l^2 / (2 EI) (shear does not rotate the section), exactly."""
    K = timoshenko_beam_stiffness(RAIL.EI, RAIL.kappa_GA, length)
    u = np.linalg.solve(K[2:, 2:], np.array([P, 0.0]))
    y_tip = P * length**3 / (3 * RAIL.EI) + P * length / RAIL.kappa_GA
    assert u[0] == pytest.approx(y_tip, rel=1e-12)
    assert u[1] == pytest.approx(P * length**2 / (2 * RAIL.EI), rel=1e-12)
    # tip moment M: y = M l^2 / (2 EI), psi = M l / EI
    u = np.linalg.solve(K[2:, 2:], np.array([0.0, P]))
    assert u[0] == pytest.approx(P * length**2 / (2 * RAIL.EI), rel=1e-12)
    assert u[1] == pytest.approx(P * length / RAIL.EI, rel=1e-12)


def test_element_rigid_body_modes_and_symmetry():
    l = 0.6
    K = timoshenko_beam_stiffness(RAIL.EI, RAIL.kappa_GA, l)
    assert np.allclose(K, K.T, rtol=0, atol=0)
    scale = np.abs(K).max()
    assert np.abs(K @ [1.0, 0.0, 1.0, 0.0]).max() < 1e-12 * scale  # translation
    assert np.abs(K @ [0.0, 1.0, l, 1.0]).max() < 1e-12 * scale  # rotation y = x, psi = 1
    assert np.sum(np.linalg.eigvalsh(K) > 1e-9 * scale) == 2


def test_element_euler_limit():
    """kappa_GA -> inf gives the Euler-Bernoulli beam element."""
    l = 0.6
    K = timoshenko_beam_stiffness(EI, 1e20, l)
    K_eb = EI / l**3 * np.array(
        [[12, 6 * l, -12, 6 * l], [6 * l, 4 * l**2, -6 * l, 2 * l**2],
         [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l**2, -6 * l, 4 * l**2]]
    )  # fmt: skip
    assert np.allclose(K, K_eb, rtol=1e-9, atol=0)


def test_nodal_solution_independent_of_subdivision():
    """The elements are exact in statics: splitting every bay into 3 elements leaves the
    nodal solution unchanged (to round-off)."""
    for lx in (0.0, 0.3, 0.17):
        a = static_solution(TABLE3, P, lx)
        b = static_solution(TABLE3, P, lx, subdivide=3)
        on_a = np.searchsorted(b["x_rail"], a["x_rail"] - 1e-12)
        assert np.allclose(b["x_rail"][on_a], a["x_rail"], rtol=0, atol=1e-12)
        assert np.max(np.abs(b["y_rail"][on_a] - a["y_rail"])) < 1e-10 * a["y_load"]
        assert np.max(np.abs(b["y_sleeper"] - a["y_sleeper"])) < 1e-10 * a["y_load"]


# --- equilibrium and symmetry ----------------------------------------------------------------


@pytest.mark.parametrize("track", [TABLE1, TABLE3], ids=["sleeper_spring", "ballasted"])
@pytest.mark.parametrize("load_x", [0.0, 0.3])
@pytest.mark.parametrize("voids", [{}, {0: 1.0}, {1: 1.0, 3: 0.5}])
def test_ground_reactions_balance_the_load(track, load_x, voids):
    """Sum of ground reactions = load; the pads and the sleeper supports each carry it too."""
    s = static_solution(track, P, load_x, voids=voids)
    assert s["ground_reaction_total"] == pytest.approx(P, rel=1e-9)
    assert np.sum(s["pad_force"]) == pytest.approx(P, rel=1e-9)
    assert np.sum(s["support_force"]) == pytest.approx(P, rel=1e-9)
    assert s["y_load"] > 0.0  # downward positive


@pytest.mark.parametrize("track", [TABLE1, TABLE3], ids=["sleeper_spring", "ballasted"])
def test_symmetry_load_over_sleeper(track):
    """Load over sleeper 0: y and the sleeper/ballast response are even in x, psi is odd."""
    s = static_solution(track, P, 0.0)
    assert s["x_rail"][s["load_node"]] == 0.0
    assert np.allclose(s["x_rail"], -s["x_rail"][::-1], rtol=0, atol=1e-12)
    tol = 1e-10 * s["y_load"]
    assert np.max(np.abs(s["y_rail"] - s["y_rail"][::-1])) < tol
    assert np.max(np.abs(s["psi_rail"] + s["psi_rail"][::-1])) < tol
    assert np.max(np.abs(s["y_sleeper"] - s["y_sleeper"][::-1])) < tol
    assert np.max(np.abs(s["y_ballast"] - s["y_ballast"][::-1])) < tol
    assert np.argmax(s["y_rail"]) == s["load_node"]


def test_symmetry_load_at_midspan():
    """Load at mid-span (0.3 m): sleepers 0 and 1 respond alike (the ends, 36 m away, break
    the mirror symmetry only by a negligible amount)."""
    s = static_solution(TABLE3, P, 0.3)
    i0 = int(np.flatnonzero(s["sleeper_index"] == 0)[0])
    for d in range(5):
        assert s["y_sleeper"][i0 - d] == pytest.approx(s["y_sleeper"][i0 + 1 + d], rel=1e-9)
    assert s["psi_rail"][s["load_node"]] == pytest.approx(0.0, abs=1e-9 * s["y_load"])


def test_midspan_load_deflects_more_than_over_sleeper():
    """Directly over a support the rail is stiffer than between two supports."""
    for track in (TABLE1, TABLE3):
        assert static_solution(track, P, 0.3)["y_load"] > static_solution(track, P, 0.0)["y_load"]


# --- limits and consistency between support kinds -----------------------------------------------


def test_dense_support_tends_to_winkler():
    """Sleepers at spacing L_s with series support stiffness k_f L_s tend to the continuous
    Winkler foundation k_f (tmem.analytic.winkler, static). At L_s = 0.6 m the deflection under the
    load is within a few % (about -4 % over a sleeper, +6 % at mid-span), and the error
    falls like L_s^2 (second order)."""
    k_f = 2.0e8
    y_w = float(steady_state_deflection(RAIL, k_f, 0.0, 0.0, P, 0.0))
    spacings = np.array([0.6, 0.3, 0.15, 0.075])
    err_on, err_mid = [], []
    for ls in spacings:
        k_t = k_f * ls
        k2 = 1e4 * k_t
        k1 = 1.0 / (1.0 / k_t - 1.0 / k2)  # pad and sleeper support in series give k_t
        track = Track("sleeper_spring", RAIL, ls, k1=k1, k2=k2)
        n = int(2 * np.ceil(20.0 / ls)) + 1  # +-20 m of rail
        err_on.append(static_solution(track, P, 0.0, n)["y_load"] / y_w - 1.0)
        err_mid.append(static_solution(track, P, ls / 2, n)["y_load"] / y_w - 1.0)
    err_on, err_mid = np.array(err_on), np.array(err_mid)
    assert -0.06 < err_on[0] < 0.0 < err_mid[0] < 0.08
    assert abs(err_on[-1]) < 1e-3 and abs(err_mid[-1]) < 1e-3
    for err in (np.abs(err_on), np.abs(err_mid)):
        # the coarsest spacing (beta L_s ~ 1) is pre-asymptotic: fit the finer three
        slope = np.polyfit(np.log(spacings[1:]), np.log(err[1:]), 1)[0]
        assert slope == pytest.approx(2.0, abs=0.1)
        assert 3.8 < err[-2] / err[-1] < 4.3


def test_ballasted_with_rigid_subgrade_equals_sleeper_spring():
    """k3 -> inf and k_bs = 0 pins the ballast nodes: the ballasted model reduces to the
    sleeper-spring one."""
    base = dict(sleeper_spacing=0.6, k1=120e6, k2=180e6)
    a = static_solution(Track("sleeper_spring", RAIL, **base), P, 0.3)
    b = static_solution(Track("ballasted", RAIL, k3=1e16, k_bs=0.0, **base), P, 0.3)
    assert np.max(np.abs(a["y_rail"] - b["y_rail"])) < 1e-6 * a["y_load"]
    assert np.max(np.abs(b["y_ballast"])) < 1e-6 * a["y_load"]


def test_ballast_shear_spreads_the_load():
    """Shear coupling of the ballast masses spreads the load over more sleepers: the ground
    reaction under the loaded sleeper falls and the rail deflects less."""
    no_shear = Track("ballasted", RAIL, 0.6, k1=120e6, k2=180e6, k3=120e6, k_bs=0.0)
    a = static_solution(no_shear, P, 0.0)
    b = static_solution(TABLE3, P, 0.0)
    i0 = int(np.flatnonzero(b["sleeper_index"] == 0)[0])
    assert b["ground_reaction"][i0] < a["ground_reaction"][i0]
    assert b["y_load"] < a["y_load"]


# --- voids -------------------------------------------------------------------------------------


@pytest.mark.parametrize("track", [TABLE1, TABLE3], ids=["sleeper_spring", "ballasted"])
def test_hanging_sleeper_carries_nothing(track):
    """A fully hanging sleeper (loss 1) transmits no force through its pad or its support; the
    rail above it deflects more, and more than with a half loss."""
    full = static_solution(track, P, 0.0)
    half = static_solution(track, P, 0.0, voids={0: 0.5})
    hang = static_solution(track, P, 0.0, voids={0: 1.0})
    i0 = int(np.flatnonzero(hang["sleeper_index"] == 0)[0])
    assert hang["support_force"][i0] == 0.0
    assert abs(hang["pad_force"][i0]) < 1e-9 * P
    assert hang["y_sleeper"][i0] == pytest.approx(hang["y_load"], rel=1e-9)
    assert full["y_load"] < half["y_load"] < hang["y_load"]


# --- bad input ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(n_sleepers=120),
        dict(n_sleepers=1),
        dict(load_x=40.0),
        dict(voids={61: 1.0}),
        dict(voids={0: 1.5}),
        dict(subdivide=0),
    ],
)
def test_bad_input_is_rejected(kwargs):
    args = dict(track=TABLE3, load=P, load_x=0.0) | kwargs
    with pytest.raises(ValueError):
        static_solution(**args)


def test_winkler_track_is_rejected():
    with pytest.raises(ValueError):
        static_solution(Track("winkler", RAIL, winkler_k=2e8), P, 0.0)
