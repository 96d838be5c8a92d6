"""DAF plots: the four PNGs are written, complete, and atomically."""

from __future__ import annotations

import numpy as np

from tmem import plots
from tmem import stats as st

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_write_plots_creates_four_pngs(tmp_path):
    """write_plots on a synthetic ensemble writes four non-empty PNG files (PNG signature
    bytes) into a fresh folder and leaves no .tmp files behind."""
    rng = np.random.default_rng(11)
    n = 400
    speed = rng.uniform(240.0, 330.0, n)
    daf = 1.0 + 0.1 * rng.lognormal(0.0, 0.5, n)
    thresholds = (1.2, 1.3, 1.5)
    summary = st.summarize(daf, speed, daf > 1.4, thresholds=thresholds)
    out = tmp_path / "plots"
    paths = plots.write_plots(out, daf, speed, summary, thresholds)
    assert [p.name for p in paths] == list(plots.PLOT_FILES)
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000
        assert data[:8] == PNG_SIGNATURE
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
    assert sorted(p.name for p in out.iterdir()) == sorted(plots.PLOT_FILES)
