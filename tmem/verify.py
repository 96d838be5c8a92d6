"""The verification ladder (docs/model.md, "Verification ladder") at sizes that finish in a
few minutes.

Every rung is a function returning :class:`Check` rows: what was measured, what it is
compared with, the accepted interval and whether it passed. ``tmem verify`` prints them as a
table; the tests assert on the same functions.

1. **Continuous foundation.** A constant load moving along the Table 3 rail on a damped
   Winkler foundation (5 % of critical damping) at 0.3 and 0.9 times the critical speed:
   the settled deflection under the load against the closed-form steady state
   (:func:`tmem.analytic.winkler.steady_state_deflection`).
2. **Static.** A 100 kN load at rest over a sleeper and at mid-span of the Table 3 track:
   tmem's static start against the exact solution of :mod:`tmem.analytic.exact_static` (sleepers on
   mesh nodes, and inside elements with the in-element compliance: exact to round-off), and
   vertical equilibrium (ground reactions = load).
3. **Sheng et al. (section 4.1).** The steady state repeats from bay to bay.
4. **Source paper, section 4.2 (Fig. 6 and 7).** Cases 1-9 at 240, 320 and 360 km/h in one
   batch: case 2 about 9 % below case 1, the peak of cases 3-6 in case 4 near 122.9 kN,
   cases 6-9 equal to case 1 at 320 km/h; case 2 the lowest and the highest in cases 3-5,
   moving to wider spacing as the speed rises.
5. **Convergence and cross-method agreement.** The case-1 peak against the time step
   (4e-5, 2e-5, 1e-5 s) and the element length (0.5, 0.25, 0.125 m); a short case (one wheel over a hanging sleeper) in the batch engine
   against the single-instance reference integrator (:func:`tmem.reference.run_reference`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from .scenario import bundled_path, load_scenario, scenario_from_dict

__all__ = ["Check", "RUNGS", "format_table", "run_ladder"]

# Table 3 rail (Chinese 60 kg/m); G A and rho I from steel's E, nu, rho (paper_4_2_case1.toml)
TABLE3_RAIL = {"mass_per_length_kg_m": 60.64, "EI_Nm2": 6.7557e6, "shear_coefficient": 0.4,
               "youngs_modulus_Pa": 2.1e11, "poisson_ratio": 0.3, "density_kg_m3": 7850.0}
TABLE3_TRACK = {
    "kind": "ballasted", "sleeper_spacing_m": 0.6, "pad_stiffness_N_m": 120e6,
    "pad_damping_Ns_m": 7.5e4, "sleeper_mass_kg": 130.0, "ballast_stiffness_N_m": 180e6,
    "ballast_damping_Ns_m": 5.88e4, "ballast_mass_kg": 460.0, "subgrade_stiffness_N_m": 120e6,
    "subgrade_damping_Ns_m": 3.12e4, "ballast_shear_stiffness_N_m": 78e6,
    "ballast_shear_damping_Ns_m": 8e4, "self_weight": False, "rail": TABLE3_RAIL,
}
PAPER_CASE4_PEAK_N = 122.9e3  # section 4.2: the peak of cases 3-6 at 320 km/h, in case 4


@dataclass(frozen=True)
class Check:
    """One verified statement: ``measured`` [unit] must lie in ``[lo, hi]``; ``expected`` is
    the target value (the exact solution, the paper's number; NaN where the statement is an
    inequality) and ``tolerance`` says in words how far from it is accepted."""

    rung: int
    name: str
    measured: float
    expected: float
    lo: float
    hi: float
    unit: str
    tolerance: str

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.measured) and self.lo <= self.measured <= self.hi)

    def as_dict(self) -> dict:
        """JSON-ready: a non-finite value (an open bound, a NaN measurement) becomes None."""
        d = asdict(self)
        d["passed"] = self.passed
        for k in ("measured", "expected", "lo", "hi"):
            if not math.isfinite(d[k]):
                d[k] = None
        return d


# --- rung 1 ------------------------------------------------------------------------------

def winkler_checks() -> list[Check]:
    from .simulate import run_batch
    from .analytic.winkler import critical_speed, steady_state_deflection

    k_f, load, dt, h, half = 2.0e8, 1.0e5, 2.0e-5, 0.2, 40.0
    c_f = 0.05 * 2.0 * math.sqrt(k_f * TABLE3_RAIL["mass_per_length_kg_m"])  # 5 % critical

    def scenario(speed):
        # 0.15 s of settling: the free waves decay like exp(-zeta omega_0 t) = 1e-6 by then
        return scenario_from_dict({
            "name": "verify_winkler", "speed_mps": speed,
            "track": {"kind": "winkler", "winkler_stiffness_N_m2": k_f,
                      "winkler_damping_Ns_m2": c_f, "self_weight": False, "rail": TABLE3_RAIL},
            "vehicle": {"kind": "load", "static_load_N": load},
            "numerics": {"dt_s": dt, "element_length_m": h, "length_ahead_m": half,
                         "length_behind_m": half, "run_in_m": 0.15 * speed, "start_m": 0.0,
                         "passage_m": 0.01 * speed, "record_every": 10},
        })[0]

    rail = scenario(100.0).track.rail
    v_cr = critical_speed(rail, k_f)
    fractions = (0.3, 0.9)
    scs = [scenario(f * v_cr) for f in fractions]
    out = []
    for f, sc, r in zip(fractions, scs, run_batch(scs)):
        exact = float(steady_state_deflection(rail, k_f, c_f, sc.speed, load, np.array([0.0]))[0])
        err = 100.0 * (r.rail_deflection[-1, 0] / exact - 1.0) if not r.diverged else math.nan
        out.append(Check(1, f"Winkler load at {f:g} v_cr ({sc.speed:.0f} m/s): deflection "
                            "vs closed form", err, 0.0, -1.0, 1.0, "%", "within 1 %"))
    return out


# --- rung 2 ------------------------------------------------------------------------------

def static_checks() -> list[Check]:
    from .analytic.exact_static import static_solution
    from .instance import build_instance
    from .laws import slot_of

    load = 1.0e5

    def scenario(x0, h):
        # the load at rest: front-wheel x at t = 0 is start - run_in = x0
        return scenario_from_dict({
            "name": "verify_static", "speed_kmh": 5.0, "track": TABLE3_TRACK,
            "vehicle": {"kind": "load", "static_load_N": load},
            # (the static state only: no step is run; dt below the explicit part's limit)
            "numerics": {"dt_s": 2e-5, "element_length_m": h, "length_ahead_m": 30.0,
                         "length_behind_m": 30.0, "run_in_m": 0.0, "start_m": x0,
                         "passage_m": 1.2},
        })[0]

    out = []
    for where, x0 in (("over a sleeper", 0.0), ("at mid-span", 0.3)):
        ref = static_solution(scenario(x0, 0.3).track, load, x0)["y_load"]
        for h, lo, hi, tol in ((0.3, -1e-7, 1e-7, "1e-9 relative (exact)"),
                               (0.25, -1.0, 1.0, "within 1 %")):
            inst = build_instance(scenario(x0, h))
            y = float(inst.u0[inst.wheel_dofs[0]])
            kind = "on nodes" if h == 0.3 else "inside elements"
            out.append(Check(2, f"static load {where}, sleepers {kind} (h {h} m): deflection "
                                "vs exact", 100.0 * (y / ref - 1.0), 0.0, lo, hi, "%", tol))
        if x0 == 0.0:
            slots = [slot_of(i, inst.n_slots) for i in range(inst.sleeper_lo, inst.sleeper_hi + 1)]
            reaction = float(np.sum(inst.scenario.track.k3 * inst.yb0[slots]))
            out.append(Check(2, "static equilibrium: ground reactions / load - 1",
                             reaction / load - 1.0, 0.0, -1e-6, 1e-6, "-", "within 1e-6"))
    return out


# --- rung 3 ------------------------------------------------------------------------------

def sheng_bays(passage_bays: int = 3, overrides=()) -> tuple[np.ndarray, np.ndarray]:
    """The Sheng et al. case (scenarios/sheng_4_1.toml) over ``passage_bays`` sleeper bays
    after its run-in: (position [m] (n,), contact force [N] (n,))."""
    from .simulate import run_batch

    sc, _ = load_scenario(bundled_path("sheng_4_1.toml"),
                          [f"numerics.passage_m={0.6 * passage_bays!r}", *overrides])
    (r,) = run_batch([sc])
    return r.position, r.contact_force[:, 0]


def bay_to_bay(x: np.ndarray, force: np.ndarray, spacing: float = 0.6):
    """Split a recorded series into whole sleeper bays [x0 + k L_s, x0 + (k+1) L_s] of equal
    sample count: (bays, shape (n_bays, n_per_bay + 1), max |bay k+1 - bay k| [N] per pair,
    dynamic amplitude = half the peak-to-peak force over the bays [N])."""
    n_per = int(round(spacing / (x[1] - x[0])))
    n_bays = (len(x) - 1) // n_per
    bays = np.stack([force[k * n_per : (k + 1) * n_per + 1] for k in range(n_bays)])
    diffs = np.abs(np.diff(bays, axis=0)).max(axis=1)
    amplitude = 0.5 * (bays.max() - bays.min())
    return bays, diffs, amplitude


def sheng_checks() -> list[Check]:
    x, f = sheng_bays(3)
    _, diffs, amp = bay_to_bay(x, f)
    return [Check(3, "Sheng: change between consecutive bays / dynamic amplitude",
                  100.0 * float(diffs.max()) / amp, 0.0, 0.0, 0.5, "%", "below 0.5 %")]


# --- rung 4 ------------------------------------------------------------------------------

def paper_forces(speeds_kmh=(240.0, 320.0, 360.0), cases=tuple(range(1, 10)),
                 overrides=()) -> dict[float, dict[int, float]]:
    """Maximum contact force [N] (over the wheels and the passage) of the section 4.2 cases at
    each speed, the numerics of scenarios/paper_4_2_case1.toml: ``{speed_kmh: {case: F}}``.
    One batched ensemble (:func:`tmem.paper_cases.run_sweep`)."""
    from .paper_cases import build_grid, run_sweep

    pts = build_grid(bundled_path("paper_4_2_case1.toml"), cases, speeds_kmh, overrides,
                     figure=False)
    res = run_sweep(pts)
    out: dict[float, dict[int, float]] = {}
    for p, r in zip(pts, res):
        out.setdefault(p.speed_kmh, {})[p.case] = (math.nan if r.diverged
                                                   else float(np.max(r.max_contact_force)))
    return out


def paper_checks(forces: dict[float, dict[int, float]] | None = None) -> list[Check]:
    forces = forces or paper_forces()
    f = forces[320.0]
    c1 = f[1]
    peak_case = max((3, 4, 5, 6), key=lambda k: f[k])
    out = [
        Check(4, "320 km/h: case 2 vs case 1 (paper: about -9 %)",
              100.0 * (f[2] / c1 - 1.0), -9.0, -13.0, -5.0, "%", "5 to 13 % lower"),
        Check(4, "320 km/h: highest of cases 3-6 (paper: case 4)",
              float(peak_case), 4.0, 4.0, 4.0, "case", "exactly"),
        Check(4, "320 km/h: largest force of cases 3-5 (paper: 122.9 kN)",
              max(f[k] for k in (3, 4, 5)) / 1e3, PAPER_CASE4_PEAK_N / 1e3,
              0.97 * PAPER_CASE4_PEAK_N / 1e3, 1.03 * PAPER_CASE4_PEAK_N / 1e3, "kN", "3 %"),
        Check(4, "320 km/h: cases 6-9, largest deviation from case 1",
              100.0 * max(abs(f[k] / c1 - 1.0) for k in (6, 7, 8, 9)), 0.0, 0.0, 1.0, "%",
              "within 1 %"),
    ]
    for v in sorted(forces):
        fv = forces[v]
        lowest_other = min(x for k, x in fv.items() if k != 2)
        out.append(Check(4, f"{v:g} km/h: case 2 vs the lowest other case (paper: < 0)",
                         100.0 * (fv[2] / lowest_other - 1.0), math.nan, -math.inf, 0.0, "%",
                         "below 0"))
    top = {v: max(forces[v], key=forces[v].get) for v in forces}
    for v in sorted(top):
        out.append(Check(4, f"{v:g} km/h: case with the largest force (paper: 3-5)",
                         float(top[v]), math.nan, 3.0, 5.0, "case", "3 to 5"))
    speeds = sorted(top)
    out.append(Check(4, f"highest case at {speeds[-1]:g} minus at {speeds[0]:g} km/h "
                        "(paper: wider spacing at higher speed)",
                     float(top[speeds[-1]] - top[speeds[0]]),
                     math.nan, 1.0, math.inf, "cases", ">= 1"))
    return out


# --- rung 5 ------------------------------------------------------------------------------

# Case 1 shortened to what the void needs (tools/convergence_study.py): the segment front at
# the start (-3 - 10 + 8 = -5 m) is ahead of the void at x = 0 and the last wheel passes it.
_SHORT = ["numerics.run_in_m=10", "numerics.start_m=-3", "numerics.passage_m=24",
          "numerics.length_ahead_m=8", "numerics.length_behind_m=8"]


def convergence_checks() -> list[Check]:
    from .simulate import run_batch

    dts = (4e-5, 2e-5, 1e-5)
    scs = [load_scenario(bundled_path("paper_4_2_case1.toml"), [*_SHORT, f"numerics.dt_s={dt}"])[0]
           for dt in dts]
    p = [float(np.max(r.max_contact_force)) for r in run_batch(scs, record=False)]
    hs = (0.5, 0.25, 0.125)
    scs = [load_scenario(bundled_path("paper_4_2_case1.toml"),
                         [*_SHORT, "numerics.dt_s=2e-5", f"numerics.element_length_m={h}"])[0]
           for h in hs]
    q = [float(np.max(r.max_contact_force)) for r in run_batch(scs, record=False)]
    return [Check(5, f"case 1 peak, dt {dts[k]:g} -> {dts[k + 1]:g} s: change",
                  100.0 * abs(p[k] / p[k + 1] - 1.0), 0.0, 0.0, 0.5, "%", "below 0.5 %")
            for k in range(2)] + [
            Check(5, f"case 1 peak, element {hs[k]:g} -> {hs[k + 1]:g} m: change",
                  100.0 * abs(q[k] / q[k + 1] - 1.0), 0.0, 0.0, 0.5, "%", "below 0.5 %")
            for k in range(2)]


def reference_checks() -> list[Check]:
    from .reference import run_reference
    from .simulate import run_batch

    # one wheel (Table 2 wheelset under the as-is static wheel load) at 320 km/h over a fully
    # hanging sleeper of the Table 3 track; coarse and short, it is about the integrators
    sc = scenario_from_dict({
        "name": "verify_reference", "speed_kmh": 320.0, "track": TABLE3_TRACK,
        "vehicle": {"kind": "wheel", "wheelset_mass_kg": 750.0, "static_load_N": 82448.145},
        "contact": {"kind": "hertz", "hertz_constant_m_N23": 4.27e-8},
        "voids": [{"sleeper": 0}],
        "numerics": {"dt_s": 4e-5, "element_length_m": 0.5, "length_ahead_m": 8.0,
                     "length_behind_m": 8.0, "run_in_m": 10.0, "start_m": -3.0,
                     "passage_m": 6.0},
    })[0]
    (fast,) = run_batch([sc])
    ref = run_reference(sc)
    peak = 100.0 * abs(float(fast.max_contact_force[0] / ref.max_contact_force[0]) - 1.0)
    series = float(np.abs(fast.contact_force - ref.contact_force).max() / fast.static_wheel_load[0])
    return [Check(5, "batch vs reference integrator: peak contact force", peak, 0.0, 0.0,
                  0.5, "%", "within 0.5 %"),
            Check(5, "batch vs reference: largest series difference / static load",
                  100.0 * series, 0.0, 0.0, 1.0, "%", "within 1 %")]


RUNGS: dict[int, tuple[str, Callable[[], list[Check]]]] = {
    1: ("continuous foundation (Winkler), moving load", winkler_checks),
    2: ("static: exact solution, equilibrium", static_checks),
    3: ("Sheng et al. (section 4.1): periodic steady state", sheng_checks),
    4: ("source paper section 4.2: cases 1-9", paper_checks),
    5: ("convergence in dt and element length; batch vs reference", lambda: convergence_checks() + reference_checks()),
}


def run_ladder(rungs=None, progress: Callable[[str], None] | None = None) -> list[Check]:
    """Run the chosen rungs (default all, in order); ``progress`` gets a line per rung."""
    checks: list[Check] = []
    for k in sorted(rungs or RUNGS):
        title, fn = RUNGS[k]
        t0 = time.perf_counter()
        if progress:
            progress(f"rung {k}: {title} ...")
        got = fn()
        checks.extend(got)
        if progress:
            bad = sum(not c.passed for c in got)
            progress(f"rung {k}: {len(got) - bad}/{len(got)} passed in "
                     f"{time.perf_counter() - t0:.0f} s")
    return checks


def _num(v: float, unit: str) -> str:
    if not math.isfinite(v):
        return "-inf" if v < 0 else ("inf" if v > 0 else "nan")
    if unit in ("case", "cases"):
        return f"{v:g}"
    if v != 0.0 and (abs(v) < 1e-3 or abs(v) >= 1e5):
        return f"{v:.3e}"
    return f"{v:.4g}"


def format_table(checks: list[Check]) -> str:
    """A plain-text table: rung, check, measured, expected, tolerance, pass (the accepted
    interval [lo, hi] is in :meth:`Check.as_dict`)."""
    head = ("rung", "check", "measured", "expected", "tolerance", "pass")
    rows = []
    for c in checks:
        unit = "" if c.unit in ("-", "case", "cases") else f" {c.unit}"
        expected = "-" if math.isnan(c.expected) else _num(c.expected, c.unit) + unit
        rows.append((str(c.rung), c.name, _num(c.measured, c.unit) + unit, expected, c.tolerance,
                     "PASS" if c.passed else "FAIL"))
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    line = "  ".join("{:<%d}" % w for w in widths)
    out = [line.format(*head), line.format(*("-" * w for w in widths))]
    out += [line.format(*r) for r in rows]
    n_bad = sum(not c.passed for c in checks)
    out.append(f"{len(checks) - n_bad} of {len(checks)} checks passed"
               + (f"; {n_bad} FAILED" if n_bad else ""))
    return "\n".join(out)
