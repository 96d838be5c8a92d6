"""The independent static solution of a discretely supported Timoshenko rail, for the tests.

It lives in :mod:`tmem.exact_static` (``tmem verify`` uses it too); nothing in it comes from
tmem's moving-element discretisation.
"""

from tmem.exact_static import static_solution, timoshenko_beam_stiffness  # noqa: F401

__all__ = ["static_solution", "timoshenko_beam_stiffness"]
