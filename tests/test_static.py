"""Rung 2 of the verification ladder (docs/model.md, "Verification ladder"): static and
quasi-static response.

A 100 kN point load (vehicle kind ``"load"``, at r = 0) rests over a sleeper or at mid-span on
the Table 3 ballasted track and on the Table 1 sleeper-on-spring track (weightless tracks:
``self_weight = false``). tmem's static start (``build_instance(sc).u0``, ``.ys0``, ``.yb0``)
is compared with ``tmem.analytic.exact_static.static_solution``, which builds a 121-sleeper
rail (free ends 36 m from the load) from *exact* Timoshenko elements with nodes at the
sleepers and the load, so its nodal solution is exact for the discretely supported rail.

The tmem segment spans 30 m ahead of and behind the load with the rail deflection clamped at
both ends. The static deflection decays below 1e-17 of the deflection under the load 30 m
away (measured: 1e-19 to 3e-18 at the nodes next to the clamps), so the clamps take no
measurable reaction and the sleepers in the segment carry the whole load.

The front wheel's x at t = 0 is ``start_m - run_in_m`` (sleeper i at x = 0.6 i): 0 puts the
load over sleeper 0, 0.3 m at mid-span between sleepers 0 and 1.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tmem.analytic.exact_static import static_solution, timoshenko_beam_stiffness
from tmem.instance import build_instance, pad_shape
from tmem.scenario import scenario_from_dict
from tmem.simulate import run_batch
from tmem.laws import slot_of
from tmem.track import element_position
from tmem.verify import TABLE3_TRACK

LOAD = 1.0e5  # [N]
SPACING = 0.6  # [m]
HALF_LENGTH = 30.0  # [m], segment ahead of and behind the load
N_REF_SLEEPERS = 121  # independent model: sleepers -60..60, free ends at +-36 m

TRACKS = {
    # Table 3 (Chinese 60 kg/m rail; G A and rho I from E, nu, rho as in paper_4_2_case1.toml)
    "ballasted": {**TABLE3_TRACK, "sleeper_spacing_m": SPACING},
    # Table 1 (G A = 6.2289e8 N, the corrected value of sheng_4_1.toml). Its damping (none in
    # the paper) is sheng_4_1.toml's choice; statics do not depend on it, the quasi-static run
    # needs some so that the start transient dies.
    "sleeper_spring": {
        "kind": "sleeper_spring",
        "sleeper_spacing_m": SPACING,
        "pad_stiffness_N_m": 3.5e8,
        "pad_damping_Ns_m": 5e4,
        "sleeper_mass_kg": 162.0,
        "ballast_stiffness_N_m": 50e6,
        "ballast_damping_Ns_m": 5e4,
        "self_weight": False,
        "rail": {
            "mass_per_length_kg_m": 60.3665,
            "EI_Nm2": 6.4155e6,
            "shear_coefficient": 0.4,
            "shear_rigidity_N": 6.2289e8,
            "youngs_modulus_Pa": 2.1e11,
            "poisson_ratio": 0.3,
            "density_kg_m3": 7850.0,
        },
    },
}
POSITIONS = {"over_sleeper": 0.0, "mid_span": 0.3}  # front-wheel x at t = 0 [m]
# Element lengths: sleepers on nodes (0.6 m is a whole number of elements and the mid-span
# offset 0.3 m too) ...
ON_NODES = (0.3, 0.15)
# ... and sleepers inside elements: 0.6 / h = 2.4, 4.8, 9.6 elements per bay, so the
# sleepers sit at the same local coordinates xi in {0, 0.2, 0.4, 0.6, 0.8} on every mesh.
INSIDE = (0.25, 0.125, 0.0625)


def _scenario(track: str, x0: float, h: float, *, speed_kmh: float = 5.0, run_in: float = 0.0,
              passage: float = 1.2, dt: float = 2.0e-5):
    # dt: below the explicit part's limit on every element length here (2.8e-5 s on 0.0625 m
    # elements, the rail under a pad); the static tests run no steps
    data = {
        "name": f"static_{track}",
        "speed_kmh": speed_kmh,
        "track": TRACKS[track],
        "vehicle": {"kind": "load", "static_load_N": LOAD},
        "numerics": {
            "dt_s": dt,
            "element_length_m": h,
            "length_ahead_m": HALF_LENGTH,
            "length_behind_m": HALF_LENGTH,
            "run_in_m": run_in,
            "start_m": x0 + run_in,
            "passage_m": passage,
            "record_every": 1,
        },
    }
    return scenario_from_dict(data)[0]


@functools.lru_cache(maxsize=None)
def _reference(track: str, x0: float) -> dict:
    sc = _scenario(track, x0, ON_NODES[0])
    return static_solution(sc.track, LOAD, x0, n_sleepers=N_REF_SLEEPERS)


@functools.lru_cache(maxsize=None)
def _tmem_static(track: str, x0: float, h: float) -> dict:
    """tmem's static state at t = 0: deflection under the load [m]; for the sleepers in the
    segment their index, r [m], the rail deflection at the pad point [m] (through the
    element's shape functions), the sleeper and ballast displacements [m]."""
    sc = _scenario(track, x0, h)
    inst = build_instance(sc)
    idx = np.arange(inst.sleeper_lo, inst.sleeper_hi + 1)
    slots = [slot_of(int(i), inst.n_slots) for i in idx]
    r = idx * SPACING - inst.s_init
    y_pad = []
    for ri, sl in zip(r, slots):
        d, ny, _, soft, _ = pad_shape(inst, float(ri))
        # the rail at the pad: the interpolated deflection less the in-element part g P,
        # with P = soft k1 (N u - y_s) and g = (1 / soft - 1) / k1
        yi = ny @ inst.u0[d : d + 4]
        force = soft * sc.track.k1 * (yi - inst.ys0[sl])
        y_pad.append(yi - (1.0 / soft - 1.0) / sc.track.k1 * force)
    return {
        "scenario": sc,
        "inst": inst,
        "y_load": float(inst.u0[inst.wheel_dofs[0]]),
        "index": idx,
        "r": r,
        "y_pad": np.array(y_pad),
        "ys": inst.ys0[slots].copy(),
        "yb": inst.yb0[slots].copy(),
    }


def _reference_track(track: str):
    """The model Track of ``TRACKS[track]``."""
    return _scenario(track, 0.0, ON_NODES[0]).track


def _ref_at(ref: dict, idx: np.ndarray, key: str) -> np.ndarray:
    """Reference values at the sleepers ``idx`` (the reference sleepers run -60..60)."""
    pos = idx - ref["sleeper_index"][0]
    return ref[key][pos]


def _clamped_element_compliance(rail, h: float, xi: float) -> float:
    """Deflection [m/N] at local coordinate xi of a Timoshenko element of length h clamped at
    both nodes (y = psi = 0) under a unit point force there: exactly the static compliance that
    an element with the exact homogeneous shape functions misses for a force inside it (its
    nodal values are exact, the interpolated deflection at the force lacks this part)."""
    if xi < 1e-9 or xi > 1.0 - 1e-9:
        return 0.0
    K = np.zeros((6, 6))
    K[:4, :4] += timoshenko_beam_stiffness(rail.EI, rail.kappa_GA, xi * h)
    K[2:, 2:] += timoshenko_beam_stiffness(rail.EI, rail.kappa_GA, (1.0 - xi) * h)
    return float(np.linalg.solve(K[2:4, 2:4], [1.0, 0.0])[0])


def _series_support_stiffness(track) -> float:
    """Stiffness [N/m] of one sleeper's support path in series, rail seat to ground."""
    c = 1.0 / track.k1 + 1.0 / track.k2
    if track.kind == "ballasted":
        c += 1.0 / track.k3
    return 1.0 / c


# --- (a) against the independent solution ----------------------------------------------


@pytest.mark.parametrize("h", ON_NODES)
@pytest.mark.parametrize("position", POSITIONS)
@pytest.mark.parametrize("track", TRACKS)
def test_sleepers_on_nodes_match_independent_solution(track, position, h):
    """With every sleeper on a mesh node the moving-element mesh at rest is exact for the
    discretely supported rail (its interdependent Timoshenko element is the exact static
    element, and every force acts at a node), so the deflection under the load, the rail at
    each pad and every sleeper and ballast displacement equal the independent solution to
    round-off: 1e-9 relative (measured 1e-14; the truncation of either model contributes
    below 1e-17)."""
    x0 = POSITIONS[position]
    ref, got = _reference(track, x0), _tmem_static(track, x0, h)
    assert got["y_load"] == pytest.approx(ref["y_load"], rel=1e-9)
    ys_ref = _ref_at(ref, got["index"], "y_sleeper")
    scale = np.abs(ys_ref).max()
    assert np.abs(got["ys"] - ys_ref).max() < 1e-9 * scale
    rail_ref = ref["y_rail"][np.searchsorted(ref["x_rail"], got["index"] * SPACING - 1e-9)]
    assert np.abs(got["y_pad"] - rail_ref).max() < 1e-9 * ref["y_load"]
    if track == "ballasted":
        yb_ref = _ref_at(ref, got["index"], "y_ballast")
        assert np.abs(got["yb"] - yb_ref).max() < 1e-9 * np.abs(yb_ref).max()


@pytest.mark.parametrize("position", POSITIONS)
@pytest.mark.parametrize("track", TRACKS)
def test_sleepers_inside_elements_match_with_in_element_compliance(track, position):
    """With sleepers inside elements (h = 0.25, 0.125, 0.0625 m) the pad forces enter through
    the cubic shape functions, which cannot represent the shear kink under a point force
    (docs/model.md, "Point forces inside elements"). tmem puts each pad in series with the
    missing compliance g(xi) (the element clamped at both nodes, exact), so the static solution
    is exact again: deflection under the load, rail at each pad, sleeper and ballast
    displacements equal the independent solution to 1e-9 (measured ~1e-13). Without the
    correction the deflection under the load was 0.35-0.6 % low at h = 0.25 (equal, within 2 %,
    to the first-order estimate sum_i F_i^2 g(xi_i) / P): the check below would fail by five
    orders of magnitude."""
    x0 = POSITIONS[position]
    ref = _reference(track, x0)
    rail = _reference_track(track).rail
    for h in INSIDE:
        got = _tmem_static(track, x0, h)
        mesh = got["inst"].mesh
        missing = 0.0  # what the correction supplies, for the record of its size
        for i, force in zip(ref["sleeper_index"], ref["pad_force"]):
            r = i * SPACING - x0
            if mesh.r_rear < r < mesh.r_front:
                _, xi = element_position(r, mesh.r_rear, h, mesh.n_elem)
                missing += force * force * _clamped_element_compliance(rail, h, xi) / LOAD
        assert missing / ref["y_load"] > 1e-3 or h < 0.1  # the correction matters here
        assert got["y_load"] == pytest.approx(ref["y_load"], rel=1e-9), f"h = {h}"
        ys_ref = _ref_at(ref, got["index"], "y_sleeper")
        assert np.abs(got["ys"] - ys_ref).max() < 1e-9 * np.abs(ys_ref).max()
        rail_ref = np.interp(got["index"] * SPACING, ref["x_rail"], ref["y_rail"])
        on_ref = np.isin(np.round(got["index"] * SPACING, 9), np.round(ref["x_rail"], 9))
        assert np.abs(got["y_pad"] - rail_ref)[on_ref].max() < 1e-9 * ref["y_load"]
        if track == "ballasted":
            yb_ref = _ref_at(ref, got["index"], "y_ballast")
            assert np.abs(got["yb"] - yb_ref).max() < 1e-9 * np.abs(yb_ref).max()


# --- (b) equilibrium, (c) symmetry ------------------------------------------------------


@pytest.mark.parametrize("h", (0.3, 0.25))
@pytest.mark.parametrize("position", POSITIONS)
@pytest.mark.parametrize("track", TRACKS)
def test_ground_reactions_balance_the_load(track, position, h):
    """Vertical equilibrium of the static state: the ground reactions of the sleepers in the
    segment (k3 y_b under each ballast mass, or k2 y_s under each sleeper of the two-layer
    track) sum to the load within 1e-6 (measured 1e-14). The clamped rail ends and the shear
    springs to the far-field ballast outside the segment carry nothing measurable: the
    deflection 30 m from the load is below 1e-17 of that under it (asserted below 1e-12)."""
    got = _tmem_static(track, POSITIONS[position], h)
    tr = got["scenario"].track
    ground = tr.k3 * got["yb"] if track == "ballasted" else tr.k2 * got["ys"]
    assert ground.sum() == pytest.approx(LOAD, rel=1e-6)
    u0 = got["inst"].u0
    assert max(abs(u0[2]), abs(u0[-4])) < 1e-12 * got["y_load"]  # nodes next to the clamps
    edge = np.concatenate([got["ys"][:1], got["ys"][-1:], got["yb"][:1], got["yb"][-1:]])
    assert np.abs(edge).max() < 1e-12 * got["y_load"]


@pytest.mark.parametrize("h", (0.3, 0.25))
@pytest.mark.parametrize("track", TRACKS)
def test_symmetry_about_the_load(track, h):
    """A load over sleeper 0 deflects the track symmetrically: y_s(i) = y_s(-i),
    y_b(i) = y_b(-i) and the rail y(r) = y(-r); a load at mid-span between sleepers 0 and 1
    gives y_s(i) = y_s(1 - i). Both with sleepers on nodes (h = 0.3) and inside elements
    (h = 0.25: the mesh is symmetric about the load, mirrored sleepers sit at xi and 1 - xi).
    To round-off: 1e-10 of the largest value."""
    over = _tmem_static(track, POSITIONS["over_sleeper"], h)
    idx = over["index"]
    assert np.array_equal(idx, -idx[::-1])
    for key in ("ys", "yb") if track == "ballasted" else ("ys",):
        v = over[key]
        assert np.abs(v - v[::-1]).max() < 1e-10 * np.abs(v).max()
    y_rail = over["inst"].u0[0::2]
    assert np.abs(y_rail - y_rail[::-1]).max() < 1e-10 * over["y_load"]
    mid = _tmem_static(track, POSITIONS["mid_span"], h)
    assert np.array_equal(mid["index"], 1 - mid["index"][::-1])
    v = mid["ys"]
    assert np.abs(v - v[::-1]).max() < 1e-10 * np.abs(v).max()


# --- (d) quasi-static -------------------------------------------------------------------

QS_SPEED_KMH = 5.0
QS_DT = 1.0e-4  # [s]: omega dt <= 0.16 for the explicit sleepers and ballast masses


@pytest.fixture(scope="module")
def quasi_static_runs():
    """The dynamic engine at 5 km/h: start from rest over sleeper 0, run in 0.6 m, record one
    bay from x = 0.6 m (over sleeper 1) to 1.2 m (over sleeper 2). Elements of 0.3 m, so the
    sleepers lie on nodes whenever the load is over a sleeper or at mid-span."""
    scs = [_scenario(t, 0.0, 0.3, speed_kmh=QS_SPEED_KMH, run_in=0.6, passage=0.6, dt=QS_DT)
           for t in TRACKS]
    return dict(zip(TRACKS, run_batch(scs)))


@pytest.mark.parametrize("track", TRACKS)
def test_quasi_static_passage_matches_static(quasi_static_runs, track):
    """At 5 km/h (1.4 m/s, far below the track's critical speeds of several hundred m/s)
    inertia, convective and damping terms are negligible and the load drives the track through its static states: the
    rail deflection under the load at the instants it is over sleepers 1 and 2 and at mid-span
    between them equals the independent static solution within 0.5 % (the issue's
    requirement; measured 2e-6 over the sleepers, 2e-5 at mid-span). Over the bay its minimum
    and maximum are the static over-sleeper and mid-span values within 0.5 % (measured
    2e-6 and 3-4e-5). The nearest recorded sample is within V dt / 2 = 7e-5 m of each instant, where the
    deflection is stationary in x."""
    res = quasi_static_runs[track]
    assert not res.diverged
    x, d = res.position, res.rail_deflection[:, 0]
    over = _reference(track, POSITIONS["over_sleeper"])["y_load"]
    mid = _reference(track, POSITIONS["mid_span"])["y_load"]
    for x_at, static in ((0.6, over), (0.9, mid), (1.2, over)):
        k = int(np.argmin(np.abs(x - x_at)))
        assert abs(x[k] - x_at) <= 0.51 * res.scenario.speed * res.dt
        assert d[k] == pytest.approx(static, rel=5e-3), f"x = {x_at} m"
    assert d.min() == pytest.approx(over, rel=5e-3)
    assert d.max() == pytest.approx(mid, rel=5e-3)


def test_support_table_is_the_per_sleeper_law():
    """Instance.supports (the packing's and the static start's vectorised table) gives each
    sleeper what its void says, and the track's law elsewhere; instances of one scenario
    share one read-only vehicle system and one mesh."""
    from pathlib import Path

    from tmem.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / "scenarios" / "paper_4_2_case1.toml"
    sc, _ = load_scenario(path, ["voids=[{sleeper=3, gap_m=5e-4, loss=0.25}, {sleeper=-1}]",
                                 "track.tensionless_ballast=false"])
    inst = build_instance(sc)
    idx = np.arange(-4, 8)
    phi, gap, tl = inst.supports(idx)
    want = {3: (0.75, 5e-4, True), -1: (0.0, 0.0, True)}
    for k, i in enumerate(idx):
        p, g, t = want.get(int(i), (1.0, 0.0, False))
        assert (phi[k], gap[k], bool(tl[k])) == (p, g, t)
        assert inst.support_params(int(i)) == (p, g, t)
    other = build_instance(sc)
    assert other.vehicle is inst.vehicle and other.mesh is inst.mesh
    with pytest.raises(ValueError):
        inst.vehicle.K[0, 0] = 1.0
