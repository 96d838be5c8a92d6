"""Throughput of the Taichi batch against the single-instance reference path.

Case: the paper's 10-DOF vehicle on the 3-layer ballasted track (Tables 2-3), one hanging
sleeper, 320 km/h, the bundled scenario's converged numerics (dt, element length, segment).
Every instance runs the same number of steps (``--steps``); the run length is shortened
for timing only (the void is then not reached, which costs the same per step).

Prints, measured in this one run:
- the honest baseline: one instance of the same explicit-implicit step as a NumPy/SciPy time
  loop written for speed (tools/bench_baseline.py: banded triangular solves of the
  prefactorised rail matrix, vectorised sleepers), its steps per second and its agreement
  with the engine; and tmem's own all-implicit Newmark + Newton reference path;
- instance-steps per second of the Taichi batch for each batch size B (kernel time, warm),
  and including the per-batch setup (factorisation, packing); the ratio to the baseline; the
  cost per instance-step relative to B = 256; memory per instance;
- what that rate means for the default Monte Carlo: passages per second and ms per passage
  (steps of a default passage at 300 km/h, the middle of its speed range);
- achieved GFLOP/s and bytes per instance-step from the operation count of the step
  (tools/bench_baseline.py::op_count), beside this machine's f64 DGEMM GFLOP/s and
  STREAM-like bandwidth measured in the same run;
- compile time of the kernel, cold (empty offline cache) and warm, in fresh processes;
- the cost per instance-step with a random rail profile (German low-disturbance spectrum,
  1-50 m, the default Monte Carlo's) against the smooth rail at B = ``--irregularity-batch``,
  and the memory per instance of both;
- the setup of a default Monte Carlo passage (building the sample, factorisation, packing,
  upload) against its kernel time, on ``--setup-samples`` of its own samples;
- with ``--montecarlo N``: wall time and samples/s of ``tmem montecarlo`` on the default
  scenario, compile included (empty cache) and excluded (warm cache).

    python tools/bench.py [--batches 1,64,256,1024,4096] [--steps 2000] [--montecarlo 1000]
                          [--json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from tmem.engine.layout import LANES as LANES_  # noqa: E402
from tmem.scenario import load_scenario  # noqa: E402

CASE = ROOT / "scenarios" / "paper_4_2_case1.toml"
MONTECARLO = ROOT / "scenarios" / "montecarlo_default.toml"


IRREGULARITY = ["irregularity.kind=psd", "irregularity.spectrum=german_low",
                "irregularity.wavelength_min_m=1.0", "irregularity.wavelength_max_m=50.0"]


def bench_scenario(steps: int, speed_kmh: float = 320.0, irregular: bool = False, seed: int = 0):
    sc, _ = load_scenario(CASE, [f"speed_kmh={speed_kmh}"]
                          + (IRREGULARITY + [f"irregularity.seed={seed}"] if irregular else []))
    num = sc.numerics
    dist = steps * sc.speed * num.dt
    # timing only: run_in + passage = exactly ``steps`` steps
    return dataclasses.replace(sc, numerics=dataclasses.replace(num, run_in=0.0, passage=dist))


def time_taichi(B: int, steps: int, irregular: bool = False) -> dict:
    from tmem import simulate

    # with a profile, every instance its own realisation (as in a Monte Carlo)
    scs = [bench_scenario(steps, irregular=irregular, seed=k) for k in range(B)] if irregular \
        else [bench_scenario(steps)] * B
    # statistics only, no series: the ensemble mode
    simulate.run_batch(scs, record=False)  # compile (or load from the offline cache)
    t = time.perf_counter()
    simulate.run_batch(scs, record=False)
    wall = time.perf_counter() - t
    tm = dict(simulate.timing)
    n = tm["instance_steps"]
    return dict(B=B, kernel_s=tm["kernel_s"], setup_s=tm["setup_s"], wall_s=wall,
                steps_per_s=n / tm["kernel_s"], steps_per_s_with_setup=n / wall,
                bytes_per_instance=tm["engine_bytes"] / tm["capacity"])


def time_reference(steps: int) -> dict:
    from tmem.reference import run_reference

    sc = bench_scenario(steps)
    t = time.perf_counter()
    r = run_reference(sc, max_steps=steps)
    wall = time.perf_counter() - t
    return dict(steps=r.n_steps, wall_s=wall, steps_per_s=r.n_steps / wall)


_COMPILE_PROBE = """
import os, sys, time
sys.path.insert(0, {root!r}); sys.path.insert(0, {tools!r})
t0 = time.perf_counter()
from bench import bench_scenario
from tmem import simulate
scs = [bench_scenario(50)] * 64
t1 = time.perf_counter(); simulate.run_batch(scs, record=False); t2 = time.perf_counter()
simulate.run_batch(scs, record=False); t3 = time.perf_counter()
print((t2 - t1) - (t3 - t2))
"""


def compile_times() -> dict:
    code = _COMPILE_PROBE.format(root=str(ROOT), tools=str(ROOT / "tools"))
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TMEM_TAICHI_CACHE=cache, ENABLE_TAICHI_HEADER_PRINT="False")
        for label in ("cold", "warm"):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                               text=True, check=True)
            out[f"compile_{label}_s"] = float(r.stdout.strip().splitlines()[-1])
    return out


def montecarlo_passage_steps(speed_kmh: float = 300.0) -> int:
    """Steps of one passage of the default Monte Carlo scenario at ``speed_kmh`` (run-in
    included), from its numerics."""
    from tmem.ensemble import load_montecarlo
    from tmem.instance import build_instance

    base, _, _ = load_montecarlo(MONTECARLO)
    return build_instance(dataclasses.replace(base, speed=speed_kmh / 3.6)).n_total


def time_montecarlo_setup(samples: int) -> dict:
    """Setup against kernel time per passage of the default Monte Carlo, on its own samples
    (ids 8 .. 8 + samples - 1, full passages, one batch; samples 0..7 first fill the
    per-process caches that 1000 samples amortise): drawing and building each sample (static
    start, running start, rail profile), then the batch's factorisation, packing and upload
    (tmem.engine.batch.timing["setup_s"]), the kernel, and decoding; the batch runs twice
    and the second run is timed (the first compiles its shape or loads it from the cache)."""
    from tmem import simulate
    from tmem.ensemble import draw_sample, load_montecarlo, sample_scenario
    from tmem.instance import build_instance

    base, spec, _ = load_montecarlo(MONTECARLO)
    simulate.run_instances([build_instance(sample_scenario(base, draw_sample(spec, i)))
                            for i in range(8)], record=False)
    t = time.perf_counter()
    insts = [build_instance(sample_scenario(base, draw_sample(spec, i)))
             for i in range(8, 8 + samples)]
    build = time.perf_counter() - t
    simulate.run_instances(insts, record=False)
    t = time.perf_counter()
    simulate.run_instances(insts, record=False)
    wall = time.perf_counter() - t
    tm = dict(simulate.timing)
    per = dict(build_ms=1e3 * build / samples, pack_ms=1e3 * tm["setup_s"] / samples,
               kernel_ms=1e3 * tm["kernel_s"] / samples,
               decode_ms=1e3 * (wall - tm["setup_s"] - tm["kernel_s"]) / samples)
    return dict(samples=samples, **per,
                setup_share=(per["build_ms"] + per["pack_ms"]) / per["kernel_ms"])


def time_montecarlo(samples: int) -> dict:
    """Wall time of ``tmem montecarlo`` on the bundled default scenario in fresh processes:
    first with an empty kernel cache (compile included), then with the cache it left (compile
    excluded, up to the ~2 s of loading cached kernels)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, TMEM_TAICHI_CACHE=str(Path(tmp) / "cache"),
                   ENABLE_TAICHI_HEADER_PRINT="False")
        for label in ("cold", "warm"):
            cmd = [sys.executable, "-m", "tmem.cli", "montecarlo", "--samples", str(samples),
                   "--out", str(Path(tmp) / label), "--json"]
            t = time.perf_counter()
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            wall = time.perf_counter() - t
            if r.returncode != 0:
                raise RuntimeError(r.stderr[-2000:])
            summary = json.loads(r.stdout)
            out[label] = dict(wall_s=wall, samples_per_s=samples / wall,
                              p95=summary["percentiles"]["P95"]["estimate"])
    return dict(samples=samples, compile_included=out["cold"], compile_excluded=out["warm"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", default="1,64,256,1024,4096")
    ap.add_argument("--steps", type=int, default=2000, help="steps per instance")
    ap.add_argument("--ref-steps", type=int, default=300, help="steps of the reference path")
    ap.add_argument("--no-compile", action="store_true", help="skip the compile-time probe")
    ap.add_argument("--montecarlo", type=int, default=0, metavar="N",
                    help="also time `tmem montecarlo` on the default scenario with N samples")
    ap.add_argument("--setup-samples", type=int, default=256, metavar="N",
                    help="samples of the default Monte Carlo whose setup is timed against "
                         "their kernel time (0: skip)")
    ap.add_argument("--irregularity-batch", type=int, default=256, metavar="B",
                    help="batch size of the smooth-vs-random-profile comparison (0: skip)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    # Taichi's logger writes to file descriptor 1: keep stdout for the report
    sys.stdout.flush()
    stdout_fd = os.dup(1)
    os.dup2(2, 1)

    from bench_baseline import machine_peak, numpy_baseline, op_count_for

    ref = time_reference(args.ref_steps)
    sc = bench_scenario(args.steps)
    base = numpy_baseline(sc, args.steps, repeat=3, check=True)
    rows = [time_taichi(B, args.steps) for B in batches]
    ops = op_count_for(sc, args.steps, newton_iters=base["newton_iters"],
                       gs_sweeps=base["gs_sweeps"])
    peak = machine_peak()
    passage = montecarlo_passage_steps()
    b256 = next((r for r in rows if r["B"] == 256), rows[0])
    for r in rows:
        r["ratio_vs_numpy"] = r["steps_per_s"] / base["steps_per_s"]
        r["ratio_vs_reference"] = r["steps_per_s"] / ref["steps_per_s"]
        r["cost_vs_B256"] = b256["steps_per_s"] / r["steps_per_s"]
        r["passages_per_s"] = r["steps_per_s"] / passage
        r["ms_per_passage"] = 1e3 / r["passages_per_s"]
        r["gflops"] = r["steps_per_s"] * ops["flops"] / 1e9
        r["share_of_dgemm"] = r["gflops"] / peak["dgemm_gflops"]
        r["gbs_walked"] = r["steps_per_s"] * ops["bytes"] / 1e9
    comp = {} if args.no_compile else compile_times()
    if args.irregularity_batch:
        B = args.irregularity_batch
        # interleaved, the best of three each: other load on the machine only slows a run
        runs = [(time_taichi(B, args.steps), time_taichi(B, args.steps, irregular=True))
                for _ in range(3)]
        smooth = max((r[0] for r in runs), key=lambda r: r["steps_per_s"])
        rough = max((r[1] for r in runs), key=lambda r: r["steps_per_s"])
        comp["irregularity"] = dict(
            B=B, steps_per_s_smooth=smooth["steps_per_s"], steps_per_s_psd=rough["steps_per_s"],
            cost_ratio=smooth["steps_per_s"] / rough["steps_per_s"],
            bytes_per_instance_smooth=smooth["bytes_per_instance"],
            bytes_per_instance_psd=rough["bytes_per_instance"])
    if args.setup_samples:
        comp["montecarlo_setup"] = time_montecarlo_setup(args.setup_samples)
    if args.montecarlo:
        comp["montecarlo"] = time_montecarlo(args.montecarlo)
    sys.stdout.flush()
    os.dup2(stdout_fd, 1)
    report = dict(
        case=dict(scenario=str(CASE.relative_to(ROOT)), speed_kmh=320.0, dt_s=sc.numerics.dt,
                  element_length_m=sc.numerics.element_length, steps=args.steps,
                  threads=os.environ.get("TMEM_THREADS", str(os.cpu_count())),
                  montecarlo_passage_steps=passage),
        numpy_baseline=base, reference=ref, taichi=rows, op_count=ops, machine_peak=peak,
        **comp)
    if args.json:
        print(json.dumps(report, indent=2, default=float))
        return
    print(f"NumPy/SciPy baseline (one instance, same step): {base['steps_per_s']:.0f} steps/s; "
          f"peak force per wheel within {base['max_rel_diff_vs_engine']:.0e} of the engine's")
    print(f"reference path (all-implicit Newmark + Newton): {ref['steps_per_s']:.1f} steps/s")
    print(f"{'B':>6} {'inst-steps/s':>13} {'w/ setup':>10} {'x NumPy':>8} {'x ref':>7} "
          f"{'cost/B256':>9} {'kB/inst':>8} {'passages/s':>10} {'ms/pass':>8} {'GFLOP/s':>8}")
    for r in rows:
        print(f"{r['B']:>6} {r['steps_per_s']:>13.0f} {r['steps_per_s_with_setup']:>10.0f} "
              f"{r['ratio_vs_numpy']:>8.1f} {r['ratio_vs_reference']:>7.0f} "
              f"{r['cost_vs_B256']:>9.2f} {r['bytes_per_instance'] / 1e3:>8.1f} "
              f"{r['passages_per_s']:>10.1f} {r['ms_per_passage']:>8.1f} {r['gflops']:>8.2f}")
    best = max(rows, key=lambda r: r["steps_per_s"])
    print(f"passage = {passage} steps (default Monte Carlo at 300 km/h, run-in included)")
    print(f"op count: {ops['flops']:.0f} flops and {ops['bytes'] / 1e3:.1f} kB walked per "
          f"instance-step ({ops['working_set_per_group'] / 1024:.0f} KiB per group of "
          f"{LANES_} in cache); best row {best['gflops']:.2f} GFLOP/s = "
          f"{100 * best['share_of_dgemm']:.0f} % of DGEMM's {peak['dgemm_gflops']:.1f} GFLOP/s, "
          f"{best['gbs_walked']:.0f} GB/s walked (cache; STREAM from memory "
          f"{peak['stream_gbs']:.1f} GB/s)")
    if "compile_cold_s" in comp:
        print(f"compile: cold {comp['compile_cold_s']:.1f} s, warm {comp['compile_warm_s']:.1f} s")
    if "irregularity" in comp:
        ir = comp["irregularity"]
        print(f"random profile (German low, 1-50 m), B = {ir['B']}: "
              f"{ir['steps_per_s_psd']:.0f} inst-steps/s vs {ir['steps_per_s_smooth']:.0f} smooth, "
              f"cost x{ir['cost_ratio']:.3f}; {ir['bytes_per_instance_psd'] / 1e3:.1f} vs "
              f"{ir['bytes_per_instance_smooth'] / 1e3:.1f} kB/instance")
    if "montecarlo_setup" in comp:
        su = comp["montecarlo_setup"]
        print(f"setup of a default Monte Carlo passage ({su['samples']} samples, one batch): "
              f"building {su['build_ms']:.2f} ms + factorisation, packing, upload "
              f"{su['pack_ms']:.2f} ms = {100 * su['setup_share']:.1f} % of its kernel time "
              f"{su['kernel_ms']:.1f} ms (decoding {su['decode_ms']:.2f} ms)")
    if "montecarlo" in comp:
        mc = comp["montecarlo"]
        for label in ("compile_included", "compile_excluded"):
            m = mc[label]
            print(f"tmem montecarlo, default scenario, {mc['samples']} samples, "
                  f"{label.replace('_', ' ')}: {m['wall_s']:.1f} s, "
                  f"{m['samples_per_s']:.1f} samples/s")


if __name__ == "__main__":
    main()
