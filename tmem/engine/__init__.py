"""The batch integrator: many instances advanced by Taichi kernels, one instance per SIMD lane.

* ``layout`` — what the engine stores per instance: parameters, recorded channels, codes
  (pure NumPy; the reference integrator and readers use it too);
* ``kernels`` — every ``ti.`` call of tmem: the fields of a batch, the time-step kernel and
  the ``ti.func`` twins of ``tmem.laws``;
* ``batch`` — packing, upload, kernel calls and decoding into ``RunResult``.

Nothing here imports Taichi until ``kernels`` is imported (``tmem.simulate`` does that on the
first run).
"""
