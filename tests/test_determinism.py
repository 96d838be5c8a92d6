"""Determinism tier: an instance's numbers do not depend on how it is batched or threaded.

docs/model.md, "Ensembles and statistics": samples are reproducible whatever the batch size or
thread count. The engine promises this by never mixing instances in arithmetic (tmem.simulate,
tmem.engine): every instance is advanced by its own serial time loop, whichever batch, SIMD
lane or thread runs it. So the comparisons here are *bitwise*, not within a tolerance: a single
differing bit means an instance's result depends on its neighbours, its batch position or the
schedule.

Runs are short and coarse (dt = 5e-5 s, 0.5 m elements, a few metres of passage): this is
about determinism, not accuracy. All instances share one mesh and one time step, so that
the 64 of them are one kernel batch.

Run as a script (``python tests/test_determinism.py OUT.npz``) the module simulates the
thread-count batch and saves its series: the test runs it in fresh processes with
``TMEM_THREADS=1`` and ``=2``, as Taichi's thread count is fixed once per process.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENARIO = REPO_ROOT / "scenarios" / "paper_4_2_case1.toml"

# Coarse and short. The void sleepers must lie in [start, start + passage - wheelbase] =
# [-3, 2.5] m (sleepers -5..4) and ahead of the segment at the start
# (start - run_in + length_ahead = -7 m): see tmem.scenario's cross-checks.
NUMERICS = dict(dt_s=5e-5, element_length_m=0.5, length_ahead_m=2.0, length_behind_m=2.0,
                absorbing_length_m=2.0, run_in_m=8.0, start_m=-3.0, passage_m=26.0)
VOID_SLEEPERS = np.arange(-5, 5)
N_MIXED = 64
# Instances compared one by one against a run on their own (a batch of one is a kernel shape
# of its own, compiled once): a plain hanging sleeper, two voids with gaps and partial loss
# on tensionless ballast, no void at all, and a random three-void instance that is alone in
# its batch_size=7 chunk. Their positions put them in different SIMD lanes and chunks.
PROBES = (0, 13, 38, 63)
SERIES = ("contact_force", "rail_deflection", "wheel_displacement", "void_sleeper_displacement",
          "t", "position")
STATISTICS = ("max_contact_force", "min_contact_force", "max_rail_deflection",
              "max_void_sleeper_displacement", "diverged")


def _scenario(speed_kmh: float, voids: list[dict], tensionless: bool, self_weight: bool = False,
              mass_reading: str = "as_is"):
    from tmem.scenario import scenario_from_dict

    with open(SCENARIO, "rb") as f:
        data = tomllib.load(f)
    data = copy.deepcopy(data)
    data["speed_kmh"] = float(speed_kmh)
    data["voids"] = voids
    data["track"]["tensionless_ballast"] = tensionless
    data["track"]["self_weight"] = self_weight
    data["vehicle"]["mass_reading"] = mass_reading
    data["numerics"].update(NUMERICS)
    return scenario_from_dict(data, str(SCENARIO))[0]


def mixed_scenarios():
    """64 instances on one mesh: speeds 250-350 km/h, void sets of 0-3 sleepers (gaps up to
    1 mm, support-loss factors 0.3-1), tensionless ballast on/off, self-weight on/off, both
    readings of Table 2. Every seventh (0, 7, ..., 63) is at 250 km/h with three voids (the
    longest record and the most voids of its batch_size=7 chunk); the other six are
    random."""
    rng = np.random.default_rng(20261212)
    out = []
    for k in range(N_MIXED):
        if k == 0:  # probe: one fully hanging sleeper, as the paper's case 1
            out.append(_scenario(320.0, [{"sleeper": 0}], False))
            continue
        if k == 13:  # probe: partial loss and gaps on tensionless ballast, with self-weight
            out.append(_scenario(287.5, [{"sleeper": -2, "loss": 0.6, "gap_m": 2e-4},
                                         {"sleeper": 1, "loss": 1.0, "gap_m": 5e-4}],
                                 True, self_weight=True))
            continue
        if k == 38:  # probe: no void, Table 2 halved
            out.append(_scenario(341.0, [], False, mass_reading="half"))
            continue
        n_voids = 3 if k % 7 == 0 else int(rng.integers(0, 4))
        sleepers = rng.choice(VOID_SLEEPERS, size=n_voids, replace=False)
        voids = []
        for s in sorted(sleepers):
            v: dict = {"sleeper": int(s)}
            kind = rng.integers(0, 3)
            if kind >= 1:
                v["loss"] = float(rng.uniform(0.3, 1.0))
            if kind == 2:
                v["gap_m"] = float(rng.uniform(0.0, 1e-3))
            voids.append(v)
        speed = 250.0 if k % 7 == 0 else float(rng.uniform(250.0, 350.0))
        tensionless, weight = bool(rng.integers(0, 2)), bool(rng.integers(0, 2))
        # tensionless ballast needs the track's weight (tmem.scenario rejects it without)
        out.append(_scenario(speed, voids, tensionless, self_weight=weight or tensionless,
                             mass_reading="as_is" if rng.random() < 0.8 else "half"))
    return out


def _bits(a) -> tuple[tuple[int, ...], bytes]:
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
    return a.shape, a.tobytes()


def assert_bitwise_same(r1, r2, label: str) -> None:
    """Every recorded series and every passage statistic identical to the last bit."""
    for name in SERIES + STATISTICS:
        a, b = getattr(r1, name), getattr(r2, name)
        assert _bits(a) == _bits(b), (
            f"{label}: {name} differs (max |diff| = "
            f"{np.nanmax(np.abs(np.asarray(a, float) - np.asarray(b, float)), initial=0.0):.3e})")


@pytest.fixture(scope="module")
def scenarios():
    return mixed_scenarios()


@pytest.fixture(scope="module")
def mixed(scenarios):
    from tmem.simulate import run_batch

    results = run_batch(scenarios)
    assert not any(r.diverged for r in results)
    return results


def test_mixed_batch_is_varied(scenarios):
    """The batch really mixes what the kernel branches on: several speeds, void counts 0-3,
    gaps, partial losses, tensionless ballast on and off, one mesh for all."""
    speeds = {round(s.speed * 3.6, 6) for s in scenarios}
    assert len(speeds) > 40 and min(speeds) >= 250.0 and max(speeds) <= 350.0
    assert {len(s.voids) for s in scenarios} == {0, 1, 2, 3}
    voids = [v for s in scenarios for v in s.voids]
    assert any(v.gap > 0 for v in voids) and any(0 < v.loss < 1 for v in voids)
    assert {s.track.tensionless_ballast for s in scenarios} == {False, True}
    assert len({(s.numerics.element_length, s.numerics.length_ahead, s.numerics.length_behind,
                 s.numerics.dt) for s in scenarios}) == 1


@pytest.mark.parametrize("k", PROBES)
def test_alone_equals_in_mixed_batch(scenarios, mixed, k):
    """An instance run alone (a batch of one) gives bitwise the same series and statistics as
    inside the batch of 64 mixed instances: its neighbours and its lane do not leak in."""
    from tmem.simulate import run

    assert_bitwise_same(run(scenarios[k]), mixed[k], f"instance {k} alone vs in batch of 64")


def test_batch_size_splitting_is_bitwise_invariant(scenarios, mixed):
    """Splitting the 64 into kernel batches of 7 (so every instance moves to another batch,
    position and lane) changes no bit of any instance's results."""
    from tmem.simulate import run_batch

    split = run_batch(scenarios, batch_size=7)
    for k, (a, b) in enumerate(zip(split, mixed)):
        assert_bitwise_same(a, b, f"instance {k}, batch_size=7 vs 64")


def test_records_do_not_depend_on_the_chunking(scenarios, mixed):
    """The engine records into fixed rings, which are drained between chunks of steps
    (tmem.engine.batch.REC_RING, FRAME_RING). Whatever the chunks: instances recording every
    step and every third step side by side in one batch, the run advanced in chunks of 333
    steps (which do not divide the ring) and with frames every fourth recorded row, give
    bitwise the series of the batch of 64 (every third row of them), over more rows than
    the ring holds; the frames are bitwise those of the default chunks."""
    from tmem.engine.batch import REC_RING
    from tmem.simulate import run_batch

    picks = (0, 13, 38)
    every3 = [dataclasses.replace(scenarios[k], numerics=dataclasses.replace(
        scenarios[k].numerics, record_every=3)) for k in picks]
    batch = every3 + [scenarios[k] for k in picks]
    runs = {chunk: run_batch(batch, chunk_steps=chunk, frame_every=4) for chunk in (333, 4096)}
    assert len(mixed[0].t) > REC_RING  # the ring wraps round
    for j, k in enumerate(picks):
        for name in SERIES:
            full = np.asarray(getattr(mixed[k], name))
            for r, rows in ((runs[333][j], full[::3]), (runs[333][j + 3], full)):
                assert _bits(getattr(r, name)) == _bits(rows), f"instance {k} {name}"
    for a, b in zip(runs[333], runs[4096]):
        for name in ("rail_deflection", "sleeper_displacement", "ballast_displacement"):
            assert len(a.frames.rows) > 64
            assert _bits(getattr(a.frames, name)) == _bits(getattr(b.frames, name)), name


def test_the_run_length_does_not_change_the_kernel_shape(scenarios):
    """A recorded run of another length uses the same compiled kernels (field shapes are
    compile-time constants in Taichi: a new one would compile them again, 5-15 s)."""
    from tmem.engine import batch
    from tmem.simulate import run_batch

    sc = scenarios[0]
    longer = dataclasses.replace(sc, numerics=dataclasses.replace(
        sc.numerics, passage=sc.numerics.passage + 7.0))
    run_batch([sc])
    shapes = set(batch._ENGINES)
    (r,) = run_batch([longer])
    assert set(batch._ENGINES) == shapes
    assert not r.diverged and np.isfinite(r.contact_force).all()


THREAD_BATCH = (0, 13, 38, 5, 6, 7, 8, 9, 10, 11)  # probes + others: several lane groups


def _save_thread_batch(path: str) -> None:
    """Script mode: simulate THREAD_BATCH in one batch and save every series and statistic."""
    from tmem.simulate import run_batch

    scs = mixed_scenarios()
    res = run_batch([scs[k] for k in THREAD_BATCH])
    arrays = {f"{k}_{name}": np.asarray(getattr(r, name), dtype=np.float64)
              for k, r in zip(THREAD_BATCH, res) for name in SERIES + STATISTICS}
    np.savez(path, **arrays)


def test_thread_count_is_bitwise_invariant(tmp_path, mixed):
    """With 1 and with 2 Taichi threads (fresh processes, TMEM_THREADS) the same batch gives
    bitwise the same series and statistics, and both equal the in-process batch of 64."""
    saved = {}
    for threads in (1, 2):
        out = tmp_path / f"threads{threads}.npz"
        env = dict(os.environ, TMEM_THREADS=str(threads), ENABLE_TAICHI_HEADER_PRINT="False",
                   PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")]))
        proc = subprocess.run([sys.executable, __file__, str(out)], env=env, cwd=REPO_ROOT,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        with np.load(out) as z:
            saved[threads] = {name: z[name] for name in z.files}
    assert saved[1].keys() == saved[2].keys()
    for name in saved[1]:
        assert _bits(saved[1][name]) == _bits(saved[2][name]), f"{name}: 1 vs 2 threads"
    for k in THREAD_BATCH:
        for name in SERIES + STATISTICS:
            assert _bits(saved[1][f"{k}_{name}"]) == _bits(getattr(mixed[k], name)), (
                f"instance {k} {name}: subprocess batch vs in-process batch of 64")


if __name__ == "__main__":
    _save_thread_batch(sys.argv[1])
