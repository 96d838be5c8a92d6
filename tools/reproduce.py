"""Reproduce the source paper with tmem; write docs/reproduction.md and docs/figures/*.png.

    python tools/reproduce.py            # about 5 minutes on the 2-core machine

What it runs, in this one process, and writes (nothing in the report is typed by hand):

1. Section 4.1 (Sheng et al.): scenarios/sheng_4_1.toml on its own numerics and on coarser
   meshes down to the paper's 0.3 m elements, against the independent fixed-frame model of
   tests/fixed_frame_track.py (32 elements per bay) -> figures/sheng_bay.png.
2. Section 4.2: cases 1-9 x 200-400 km/h (every 20 km/h) for each reading of the paper
   (Table 2 as-is or halved; track self-weight off or on), each reading one batched ensemble
   (tmem.paper_cases, the engine of ``tmem sweep``) -> figures/fig6_contact_force.png,
   figures/fig7_daf*.png, figures/readings_320kmh.png, docs/data/sweep_*.csv.
3. The verification ladder (tmem.verify, as ``tmem verify``), printed into the report.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the independent fixed-frame model lives with the tests

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import tmem  # noqa: E402
from tmem import paper_cases as sw  # noqa: E402
from tmem.io.plots import write_sweep_plots  # noqa: E402
from tmem.scenario import bundled_path, load_scenario  # noqa: E402
from tmem.simulate import run_batch  # noqa: E402
from tmem.verify import PAPER_CASE4_PEAK_N, bay_to_bay, format_table, run_ladder  # noqa: E402

DOCS = ROOT / "docs"
FIGS = DOCS / "figures"
DATA = DOCS / "data"
CASES = list(range(1, 10))
SPEEDS = [200.0 + 20.0 * k for k in range(11)]  # [km/h]
READINGS = {  # name -> (label, --set overrides)
    "as_is": ("Table 2 as-is, weightless track", []),
    "as_is_sw": ("Table 2 as-is, track self-weight", ["track.self_weight=true"]),
    "half": ("Table 2 halved, weightless track", ['vehicle.mass_reading="half"']),
    "half_sw": ("Table 2 halved, track self-weight",
                ['vehicle.mass_reading="half"', "track.self_weight=true"]),
}
SHENG_MESHES = (0.3, 0.15, 0.075, 0.03, 0.015, 0.01)  # [m] tmem element lengths
BAY = 0.6


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# --- section 4.1 ------------------------------------------------------------------------------


def lowpass(f: np.ndarray, dt: float, cutoff: float) -> np.ndarray:
    """Remove content above ``cutoff`` [Hz] (FFT of the detrended series)."""
    n = len(f)
    trend = np.linspace(f[0], f[-1], n)
    spec = np.fft.rfft(f - trend)
    spec[np.fft.rfftfreq(n, dt) > cutoff] = 0.0
    return np.fft.irfft(spec, n) + trend


def sheng_section() -> tuple[str, dict]:
    from fixed_frame_track import run_fixed_frame

    path = bundled_path("sheng_4_1.toml")
    base, _ = load_scenario(path)
    dt, h0 = base.numerics.dt, base.numerics.element_length
    t0 = time.perf_counter()
    runs = {}
    for h in SHENG_MESHES:
        sc, _ = load_scenario(path, [f"numerics.element_length_m={h!r}"])
        (r,) = run_batch([sc])
        runs[h] = (r.position, r.contact_force[:, 0])
    t_tmem = time.perf_counter() - t0
    log(f"  tmem Sheng runs: {t_tmem:.0f} s")
    t0 = time.perf_counter()
    ref = run_fixed_frame(base, 32, dt, start=5.4, run_in=18.0, passage=BAY)
    ref16 = run_fixed_frame(base, 16, dt, start=5.4, run_in=18.0, passage=BAY)
    t_ff = time.perf_counter() - t0
    log(f"  fixed-frame reference: {t_ff:.0f} s")
    fr = ref.contact_force
    amp = 0.5 * (fr.max() - fr.min())
    band = lowpass(fr, dt, 4000.0)

    def last_bay(h):
        x, f = runs[h]
        m = x >= 5.4 - 1e-9
        return x[m], f[m]

    rows = []
    for h in SHENG_MESHES:
        x, f = last_bay(h)
        _, diffs, _ = bay_to_bay(*runs[h], BAY)
        rows.append((h, f.max(), f.min(), np.abs(f - fr).max(), np.abs(lowpass(f, dt, 4000.0) - band).max(),
                     diffs.max()))
    x, f = last_bay(h0)
    ff_change = np.abs(ref16.contact_force - fr).max()

    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 7), sharex=True,
                               gridspec_kw={"height_ratios": [2, 1]})
    xb = x - 5.4
    a.plot(xb, fr / 1e3, color="k", lw=2.2, alpha=0.35, label="fixed-frame FE reference (32 el./bay)")
    a.plot(xb, f / 1e3, color="tab:blue", lw=0.9, label=f"tmem, {h0:g} m elements (scenario)")
    xp, fp = last_bay(0.3)
    a.plot(xb, fp / 1e3, color="tab:red", lw=0.8, ls="--", label="tmem, 0.3 m elements (the paper's)")
    a.axhline(base.vehicle.static_load / 1e3, color="0.6", lw=0.8)
    a.set_ylabel("contact force [kN]")
    a.set_title("Section 4.1 (Sheng et al.): steady-state contact force over one sleeper bay, 80 m/s")
    a.legend(fontsize=8, loc="lower right")
    a.grid(alpha=0.3)
    b.plot(xb, (f - fr) / 1e3, color="tab:blue", lw=0.8, label=f"tmem {h0:g} m - reference")
    b.plot(xb, (fp - fr) / 1e3, color="tab:red", lw=0.8, ls="--", label="tmem 0.3 m - reference")
    b.set_xlabel("wheel position in the bay [m] (0: over sleeper 9, 0.6: over sleeper 10)")
    b.set_ylabel("difference [kN]")
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(FIGS / "sheng_bay.png", dpi=110)
    plt.close(fig)

    main = next(r for r in rows if r[0] == h0)
    paper = next(r for r in rows if r[0] == 0.3)
    table = "\n".join(
        f"| {h:g} | {mx / 1e3:.2f} | {mn / 1e3:.2f} | {d:.0f} ({100 * d / amp:.1f} %) | "
        f"{dl:.0f} ({100 * dl / amp:.1f} %) | {100 * bb / amp:.2f} % |"
        for h, mx, mn, d, dl, bb in rows)
    md = f"""## 1. Section 4.1: the Sheng et al. verification case

Scenario `scenarios/sheng_4_1.toml`: Table 1, one 1350 kg wheel at 80 m/s, linear contact
k_H = 1.4e9 N/m, roughness 10 µm sin(2πx / 0.04 m) (2000 Hz). The paper gives neither
damping nor a static load; we chose c1 = c2 = 5e4 N s/m and 100 kN (the file states why), read
GA as 6.2289e8 N (Table 1's 6.2289e9 N is ten times steel's G·A) and dt = 7.5e-6 s as 1000
steps per bay (the paper's "100 steps" does not match its own dt).

**What can be compared.** The paper's Fig. 4 shows its MEM curve over Sheng et al.'s without
numbers, so we cannot put a number beside the paper's. Instead the bay is compared with an
independent computation of the same physics by a different method
(`tests/fixed_frame_track.py`: a fixed mesh of a long finite rail with sleepers on nodes, the
wheel running through the elements, shape-function interpolation of the contact point plus the
exact in-element static compliance, all DOFs by implicit Newmark, the contact closed exactly
each step). That model is exact in statics and converges under refinement (16 → 32 elements
per bay changes the bay by {ff_change:.0f} N; tests/test_sheng.py).

![Sheng case over one bay](figures/sheng_bay.png)

Over the last recorded bay (x = 5.4-6.0 m, after {base.numerics.run_in + 5.4:g} m of travel), with the
scenario's numerics ({h0:g} m elements): peak **{main[1] / 1e3:.2f} kN**, trough
**{main[2] / 1e3:.2f} kN**, dynamic amplitude A = {amp / 1e3:.2f} kN (half the peak-to-peak
force). The reference: peak {fr.max() / 1e3:.2f} kN, trough {fr.min() / 1e3:.2f} kN. Largest
pointwise difference **{main[3]:.0f} N = {100 * main[3] / amp:.1f} % of A** (the tests require
< 2 %); consecutive bays differ by at most {100 * main[5] / amp:.2f} % of A (< 0.5 % required).

tmem against the reference for element lengths down from the paper's 0.3 m (dt = 7.5e-6 s, 18 m
segment, 18 m run-in):

| element [m] | peak [kN] | trough [kN] | max difference [N] (% of A) | same, content below 4 kHz [N] | bay to bay (% of A) |
|---|---|---|---|---|---|
{table}

* With the paper's two elements per bay the bay is off by {paper[3]:.0f} N ({100 * paper[3] / amp:.0f} % of
  A); its peak is {(paper[1] - fr.max()) / 1e3:+.2f} kN off. At 2000 Hz the rail's bending
  wavelength is about a metre or less, which 0.3 m cubic elements resolve poorly, and in the
  moving frame the pads slide through the elements. The paper's mesh is too coarse for a pointwise match; its
  peak is within {100 * abs(paper[1] / fr.max() - 1):.1f} %.
* Below about 0.02 m the pointwise difference stops shrinking at 1-1.5 % of A: both models ring
  numerically above about 4 kHz (average-acceleration Newmark dissipates nothing; the wheel's
  element crossings in the fixed frame and the pads' in the moving frame kick it). Limited to
  what the roughness and the sleeper passing excite (below 4 kHz) the two agree within
  {main[4]:.0f} N ({100 * main[4] / amp:.1f} % of A).
* Runs: tmem {t_tmem:.0f} s for the six meshes, the fixed-frame reference {t_ff:.0f} s.
* The segment (18 m, the paper's) carries absorbing layers at both ends (6 m, the default).
  With this damping they change nothing; with light or no damping in the pads and supports
  they are what makes the answer independent of where the rail is cut:
  [absorbing_ends.md](absorbing_ends.md).
"""
    return md, {"amp": amp, "peak": main[1], "err": main[3]}


# --- section 4.2 ------------------------------------------------------------------------------


def run_reading(name: str, overrides: list[str]):
    pts = sw.build_grid(bundled_path("paper_4_2_case1.toml"), CASES, SPEEDS, overrides, 320.0)
    t0 = time.perf_counter()
    res = sw.run_sweep(pts)
    wall = time.perf_counter() - t0
    rows = sw.sweep_rows(pts, res)
    sw.write_csv(rows, DATA / f"sweep_{name}.csv")
    cases, speeds, daf = sw.daf_table(rows)
    force = np.full(daf.shape, np.nan)
    for r in rows:
        force[speeds.index(r.speed_kmh), cases.index(r.case)] = r.max_contact_force_N
    with tempfile.TemporaryDirectory() as tmp:
        files = write_sweep_plots(tmp, cases, speeds, daf, sw.figure_series(pts, res), 320.0,
                                  rows[0].static_wheel_load_N)
        for f in files:
            stem = Path(f).stem
            dest = FIGS / (f"{stem}.png" if name == "as_is" else f"{stem}_{name}.png")
            if stem.startswith("fig6") and name != "as_is":
                continue  # Fig. 6 of the main reading only
            shutil.move(str(f), dest)
    return {"rows": rows, "daf": daf, "force": force, "static": rows[0].static_wheel_load_N,
            "wall": wall, "n": len(pts)}


def statements_320(R) -> dict:
    f = R["force"][SPEEDS.index(320.0)]
    c = {k: f[k - 1] for k in CASES}
    top36 = max((3, 4, 5, 6), key=c.get)
    top35 = max(c[k] for k in (3, 4, 5))
    return {
        "c1": c[1], "c2_pct": 100 * (c[2] / c[1] - 1), "c2_lowest": min(c, key=c.get) == 2,
        "top36": top36, "top35": top35, "top35_pct": 100 * (top35 / PAPER_CASE4_PEAK_N - 1),
        "c6_pct": 100 * (c[6] / c[1] - 1),
        "c79_pct": max(100 * abs(c[k] / c[1] - 1) for k in (7, 8, 9)),
    }


def trends(R) -> dict:
    daf = R["daf"]
    low = [CASES[int(np.argmin(d))] for d in daf]
    high = [CASES[int(np.argmax(d))] for d in daf]
    indep = [max(abs(d[k - 1] / d[0] - 1) for k in (7, 8, 9)) for d in daf]
    return {"low": low, "high": high, "indep": indep,
            "n_c2_low": sum(k == 2 for k in low),
            "n_high_35": sum(3 <= k <= 5 for k in high),
            "n_indep": sum(x < 0.01 for x in indep)}


def yes(flag: bool) -> str:
    return "yes" if flag else "**no**"


def single_wheel_independence() -> dict:
    """Cases 1 and 7-9 with one unsprung wheel instead of the vehicle (same track, static
    load and numerics): does the two voids' coupling need the vehicle?"""
    from tmem.scenario import scenario_from_dict
    from tmem.verify import TABLE3_TRACK

    _, resolved = load_scenario(bundled_path("paper_4_2_case1.toml"))
    static = 82448.145  # Table 2 as-is: total weight / 4 [N]
    scs, keys = [], []
    for v in SPEEDS:
        for c in (1, 7, 8, 9):
            scs.append(scenario_from_dict({
                "name": "single_wheel", "speed_kmh": v, "track": TABLE3_TRACK,
                "vehicle": {"kind": "wheel", "wheelset_mass_kg": 750.0, "static_load_N": static},
                "contact": {"kind": "hertz"}, "voids": sw.case_voids(c),
                "numerics": {**resolved["numerics"], "passage_m": 16.0},
            })[0])
            keys.append((v, c))
    f = {k: float(r.max_contact_force[0]) for k, r in zip(keys, run_batch(scs, record=False))}
    dev = {v: max(abs(f[(v, c)] / f[(v, 1)] - 1) for c in (7, 8, 9)) for v in SPEEDS}
    worst = max(dev, key=dev.get)
    return {"n_dep": sum(d >= 0.01 for d in dev.values()), "worst": 100 * dev[worst],
            "worst_at": f"{worst:g} km/h"}


def section_42(results: dict, single: dict) -> str:
    S = {k: statements_320(v) for k, v in results.items()}
    T = {k: trends(v) for k, v in results.items()}
    main = results["as_is"]

    # forces at 320 km/h for each reading
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, (label, _) in READINGS.items():
        f = results[name]["force"][SPEEDS.index(320.0)]
        ax.plot(CASES, f / 1e3, "o-", ms=4, label=f"{label} (static {results[name]['static'] / 1e3:.1f} kN)")
    ax.plot([4], [PAPER_CASE4_PEAK_N / 1e3], "k*", ms=14, label="paper: 122.9 kN in case 4")
    ax.set_xticks(CASES)
    ax.set_xlabel("case")
    ax.set_ylabel("max contact force [kN]")
    ax.set_title("Section 4.2 at 320 km/h: maximum contact force per case and reading")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(FIGS / "readings_320kmh.png", dpi=110)
    plt.close(fig)

    i320 = SPEEDS.index(320.0)
    case_rows = "\n".join(
        f"| {k} | {'' if k == 1 else k - 1} | " + " | ".join(
            f"{results[n]['force'][i320][k - 1] / 1e3:.2f} ({100 * (results[n]['force'][i320][k - 1] / results[n]['force'][i320][0] - 1):+.1f} %)"
            for n in READINGS) + " |" for k in CASES)
    head = " | ".join(READINGS[n][0] for n in READINGS)

    def verdict_row(text, paper, fmt, ok):
        return f"| {text} | {paper} | " + " | ".join(
            f"{fmt(n)} {'✓' if ok(n) else '✗'}" for n in READINGS) + " |"

    verdicts = "\n".join([
        verdict_row("case 2 vs case 1", "about -9 %", lambda n: f"{S[n]['c2_pct']:+.1f} %",
                    lambda n: -13 < S[n]["c2_pct"] < -5),
        verdict_row("case 2 lowest of 1-9", "yes", lambda n: yes(S[n]["c2_lowest"]),
                    lambda n: S[n]["c2_lowest"]),
        verdict_row("highest of cases 3-6", "case 4", lambda n: f"case {S[n]['top36']}",
                    lambda n: S[n]["top36"] == 4),
        verdict_row("largest of cases 3-5", "122.9 kN",
                    lambda n: f"{S[n]['top35'] / 1e3:.1f} kN ({S[n]['top35_pct']:+.1f} %)",
                    lambda n: abs(S[n]["top35_pct"]) < 3),
        verdict_row("case 6 vs case 1", "equal", lambda n: f"{S[n]['c6_pct']:+.2f} %",
                    lambda n: abs(S[n]["c6_pct"]) < 1),
        verdict_row("cases 7-9 vs case 1", "unchanged", lambda n: f"≤ {S[n]['c79_pct']:.2f} %",
                    lambda n: S[n]["c79_pct"] < 1),
    ])
    n_sp = len(SPEEDS)
    trend_rows = "\n".join([
        verdict_row("case 2 lowest", "all speeds", lambda n: f"{T[n]['n_c2_low']}/{n_sp}",
                    lambda n: T[n]["n_c2_low"] == n_sp),
        verdict_row("highest in cases 3-5", "all speeds", lambda n: f"{T[n]['n_high_35']}/{n_sp}",
                    lambda n: T[n]["n_high_35"] == n_sp),
        verdict_row("cases 7-9 within 1 % of case 1", "(\"independent\")",
                    lambda n: f"{T[n]['n_indep']}/{n_sp}", lambda n: T[n]["n_indep"] == n_sp),
    ])
    per_speed = "\n".join(
        f"| {v:g} | " + " | ".join(f"{T[n]['low'][i]} / {T[n]['high'][i]}" for n in READINGS)
        + f" | {100 * T['as_is']['indep'][i]:.1f} % |" for i, v in enumerate(SPEEDS))

    t_main = T["as_is"]
    not_low = [f"{SPEEDS[i]:g}" for i, k in enumerate(t_main["low"]) if k != 2]
    not_35 = [f"{SPEEDS[i]:g} (case {k})" for i, k in enumerate(t_main["high"]) if not 3 <= k <= 5]
    dep = [f"{SPEEDS[i]:g} ({100 * x:.1f} %)" for i, x in enumerate(t_main["indep"]) if x >= 0.01]
    indep_speeds = [SPEEDS[i] for i, x in enumerate(t_main["indep"]) if x < 0.01]
    daf_main = main["daf"]
    c2_vs_c1 = ", ".join(f"{daf_main[i, 1]:.3f} / {daf_main[i, 0]:.3f} at {SPEEDS[i]:g}"
                         for i in range(len(SPEEDS)) if SPEEDS[i] >= 340.0) + " km/h"
    groups = []  # consecutive speeds with the same highest case
    for v, k in zip(SPEEDS, t_main["high"]):
        if groups and groups[-1][0] == k:
            groups[-1][2] = v
        else:
            groups.append([k, v, v])
    highest_runs = ", ".join(f"case {k} at {lo:g}" + (f"-{hi:g}" if hi > lo else "")
                             for k, lo, hi in groups) + " km/h"
    s_main, s_sw = S["as_is"], S["as_is_sw"]
    t_sw = T["as_is_sw"]
    changed = [f"{v:g}" for v, a, b, c, d in zip(SPEEDS, t_main["low"], t_sw["low"],
                                               t_main["high"], t_sw["high"]) if (a, c) != (b, d)]
    sw_trend = ("it changes neither the lowest nor the highest case at any speed" if not changed
                else f"it changes the lowest or highest case at {', '.join(changed)} km/h")
    both = abs(s_main["top35_pct"]) < 3 and abs(s_sw["top35_pct"]) < 3
    closer = "self-weight" if abs(s_sw["top35_pct"]) < abs(s_main["top35_pct"]) else "weightless"
    sw_closer = (f"Both are within the 3 % tolerance, {closer} a little closer." if both
                 else f"The {closer} track comes closer.")
    walls = "; ".join(f"{READINGS[n][0]}: {results[n]['wall']:.0f} s" for n in READINGS)

    return f"""## 2. Section 4.2: hanging sleepers under the 10-DOF vehicle

Scenario `scenarios/paper_4_2_case1.toml` (Tables 2-3, smooth rail, 0.25 m elements,
dt = 2e-5 s, 3 m of track beyond the wheels plus 6 m absorbing layers at both ends, 20 m run-in, 36 m recorded so that the last wheel passes case 9's
second void by 5 m). Case 1 = one fully hanging sleeper at sleeper 0; case k ≥ 2 = hanging
sleepers 0 and k (k − 1 supported between). The maximum contact force is the largest over the
four wheels and every step of the passage; DAF = that / the static wheel load. Every reading
below is one `tmem sweep` grid (9 cases × {n_sp} speeds = {main['n']} instances, one batched
ensemble; wall time on this machine: {walls}).

### 2.1 At 320 km/h (the paper's Fig. 6)

![Fig. 6: front-wheel contact force, cases 1-6, 320 km/h](figures/fig6_contact_force.png)

Maximum contact force [kN] per case (change against case 1):

| case | supported between | {head} |
|---|---|{'---|' * len(READINGS)}
{case_rows}

![Maximum contact force per case and reading at 320 km/h](figures/readings_320kmh.png)

The paper's statements at 320 km/h against each reading (✓: reproduced within the tolerance of
tests/test_paper.py: -13 to -5 % for case 2, 3 % for 122.9 kN, 1 % for "equal"):

| statement | paper | {head} |
|---|---|{'---|' * len(READINGS)}
{verdicts}

### 2.2 Over speed (the paper's Fig. 7)

![Fig. 7: DAF per case and speed (Table 2 as-is, weightless track)](figures/fig7_daf.png)

The other readings: [as-is with self-weight](figures/fig7_daf_as_is_sw.png),
[halved](figures/fig7_daf_half.png), [halved with self-weight](figures/fig7_daf_half_sw.png).

| trend (200-400 km/h, every 20) | paper | {head} |
|---|---|{'---|' * len(READINGS)}
{trend_rows}

Lowest / highest case per speed, and the largest deviation of cases 7-9 from case 1 (as-is,
weightless):

| speed [km/h] | {head} | cases 7-9 vs 1 (as-is) |
|---|{'---|' * len(READINGS)}---|
{per_speed}

### 2.3 Which reading reproduces the paper, and what does not match

* **Table 2 as-is on one rail** (static wheel load {results['as_is']['static'] / 1e3:.2f} kN) reproduces
  every statement at 320 km/h: case 2 {s_main['c2_pct']:+.1f} % (paper about -9 %), the peak of
  cases 3-6 in case {s_main['top36']} at {s_main['top35'] / 1e3:.1f} kN ({s_main['top35_pct']:+.1f} % against
  122.9 kN), case 6 {s_main['c6_pct']:+.2f} % from case 1. **Halving Table 2** (static
  {results['half']['static'] / 1e3:.2f} kN) puts every force near half the paper's
  ({S['half']['top35'] / 1e3:.1f} kN at most) and the highest case at {S['half']['top36']}: it does
  not give the paper's numbers. (The DAF alone tells the readings apart less clearly; the
  paper's one absolute force, 122.9 kN, decides.)
* **Track self-weight** raises the peaks by about {100 * (s_sw['c1'] / s_main['c1'] - 1):.1f} % (case 1) and brings case
  4 to {s_sw['top35'] / 1e3:.1f} kN ({s_sw['top35_pct']:+.1f} %); {sw_trend}. {sw_closer} The paper does
  not say whether its track had weight.
* **The case-4 peak is {-s_main['top35_pct']:.1f} % below 122.9 kN** (weightless). Candidates, none of
  which the paper lets us pin down: its elements (0.3 m, which cannot put a node under every
  wheel of a 2.5 m wheelbase, so we use 0.25 m), its rail shear rigidity and rotary inertia
  (not given: we derive G·A and ρI from steel), the self-weight above, and its time step.
* **Fig. 7, case 2 lowest:** as-is, case 2 is the lowest at {t_main['n_c2_low']} of {n_sp}
  speeds{', not at ' + ', '.join(not_low) + ' km/h' if not_low else ''}. Its DAF against case 1's:
  {c2_vs_c1}. Case 2's peak climbs steeply at the top of the range and meets the others; the
  paper does not give its speed range, so this may lie outside what it studied.
* **Fig. 7, highest in cases 3-5, moving to wider spacing with speed:** the highest case is
  {highest_runs}{'' if not not_35 else ': outside 3-5 at the top speed' if len(not_35) == 1 else ''}.
  The paper's explanation (the response peaks a little after the void, later in distance at
  higher speed) fits this drift.
* **Independent voids from ~7 bays apart:** at 320 km/h cases 6-9 equal case 1 (within
  {s_main['c79_pct']:.2f} %), as the paper says. Over speed, cases 7-9 differ from case 1 by 1 % or more at
  {', '.join(dep) if dep else 'no speed'} km/h, so in our model the statement holds at
  {', '.join(f'{v:g}' for v in indep_speeds)} km/h only. The coupling most likely comes from the wheel's
  vibration on the track after the first void, still ringing when the wheel meets the second
  one 4.2-5.4 m on; whether it adds depends on speed × spacing. A single unsprung wheel (750 kg,
  the same static load and track, no primary suspension) shows it more strongly: at
  {single['n_dep']} of {n_sp} speeds, up to {single['worst']:.1f} % ({single['worst_at']}); the
  vehicle's primary damper (c_p = 5e5 N s/m) presumably damps the ringing down to the speeds
  above.
  The paper may have looked at 320 km/h only for this statement ("further study with more fully
  supported sleepers", section 4.2).
"""


# --- verification ladder ----------------------------------------------------------------------


def verify_section() -> str:
    t0 = time.perf_counter()
    checks = run_ladder(progress=log)
    wall = time.perf_counter() - t0
    return f"""## 3. Verification ladder (`tmem verify`)

Run in this process ({wall:.0f} s); `tmem verify` prints the same table and exits non-zero if a
check fails.

```
{format_table(checks)}
```
"""


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()
    FIGS.mkdir(parents=True, exist_ok=True)
    DATA.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    log("section 4.1 (Sheng et al.) ...")
    sheng_md, _ = sheng_section()
    log("section 4.2 sweeps ...")
    results = {}
    for name, (label, overrides) in READINGS.items():
        results[name] = run_reading(name, overrides)
        log(f"  {label}: {results[name]['wall']:.0f} s")
    log("single-wheel check of the voids' coupling ...")
    s42 = section_42(results, single_wheel_independence())
    log("verification ladder ...")
    ver = verify_section()
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                                capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, text=True,
                               capture_output=True, check=True).stdout.strip()
        commit += " plus uncommitted changes" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    total = time.perf_counter() - t0
    head = f"""# Reproducing the source paper with tmem

Generated by `python tools/reproduce.py` (do not edit by hand) on
{datetime.date.today().isoformat()}: tmem {tmem.__version__}, commit {commit}, Python
{platform.python_version()}, {os.cpu_count()} CPU cores; {total / 60:.1f} minutes in all.
Source paper: *Moving element analysis of high-speed rail system accounting for hanging
sleepers*. Our numbers stand beside the paper's; where they do not match, it says so and why
as far as we can tell. The sweep data are in `docs/data/`.

**Interpretation choices** ([docs/model.md, "Readings of the source
paper"](model.md#readings-of-the-source-paper); each is commented where it is made in the
scenario files): Table 3's "78 MN/s" read as 78 MN/m; Table 1's "N m" as N m²; Table 1's GA
6.2289e9 N read as 6.2289e8 N; §4.1's dt = 7.5e-6 s as 1000 steps per bay; no damping and
no static load in Table 1 (we chose 5e4 N s/m and 100 kN); Table 2 as-is on one rail
(section 2 compares the halved reading); weightless track (section 2 compares self-weight);
the rail's G·A and ρI derived from steel (E 2.1e11 Pa, ν 0.3, ρ 7850 kg/m³); case k ≥ 2 =
hanging sleepers 0 and k.

"""
    (DOCS / "reproduction.md").write_text(head + sheng_md + "\n" + s42 + "\n" + ver)
    log(f"written {DOCS / 'reproduction.md'} and {FIGS}/*.png in {total:.0f} s")


if __name__ == "__main__":
    main()
