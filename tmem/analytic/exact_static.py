"""Exact static solution of a discretely supported Timoshenko rail, independent of the solver.

Used to check the moving-element solver at rest (docs/model.md, "Verification ladder",
rung 2: ``tmem verify`` and the tests). Nothing here comes from tmem's discretisation (``tmem.rail``,
``tmem.instance``): a long finite rail (``n_sleepers`` sleepers at spacing ``L_s``, free
ends far from the load) is built from *exact* static Timoshenko beam elements
with nodes at every sleeper and at the load point, so the nodal solution is exact for this
model (point loads and springs act only at nodes).

Element (Przemieniecki, DOFs ``(y1, psi1, y2, psi2)``, ``psi`` the cross-section rotation,
``Phi = 12 EI / (kappa_GA l^2)``)::

                 EI          [ 12      6l          -12     6l        ]
    K_e = --------------     [ 6l    (4+Phi)l^2    -6l   (2-Phi)l^2  ]
          l^3 (1 + Phi)      [ -12    -6l           12    -6l        ]
                             [ 6l    (2-Phi)l^2    -6l   (4+Phi)l^2  ]

It follows from the exact homogeneous static solution of ``EI psi'' + kappa_GA (y' - psi) = 0``,
``kappa_GA (y' - psi)' = 0`` (shear force constant, ``y`` cubic, ``psi`` quadratic with
``y' - psi = -EI psi'' / kappa_GA`` constant): impose unit end values one at a time and read
off the end forces. Check: a cantilever's tip deflection under a tip load is
``P l^3 / (3 EI) + P l / kappa_GA`` exactly.

Supports under the rail node at every sleeper (downward positive, linear springs):

* ``sleeper_spring``: rail -k1- sleeper -k2- ground;
* ``ballasted``: rail -k1- sleeper -k2- ballast node -k3- ground, neighbouring ballast nodes
  coupled by shear springs ``k_bs`` (on interior nodes the force is
  ``k_bs (2 y_b,i - y_b,i-1 - y_b,i+1)``; the two end nodes have one neighbour only, so the
  shear springs are internal and the ground reactions alone balance the load).

Voids scale k2 of a sleeper by ``1 - loss``. Self-weight, gaps and tensionless supports are
not modelled (linear statics under the given load only).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from tmem.model import Track

__all__ = ["static_solution", "timoshenko_beam_stiffness"]


def timoshenko_beam_stiffness(EI: float, kappa_GA: float, length: float) -> np.ndarray:
    """Exact static stiffness matrix, shape (4, 4), of a Timoshenko beam element
    [N/m, N, N m], DOFs ``(y1 [m], psi1 [rad], y2, psi2)``."""
    l = float(length)
    phi = 12.0 * EI / (kappa_GA * l * l)
    a = (4.0 + phi) * l * l
    b = (2.0 - phi) * l * l
    K = np.array(
        [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, a, -6.0 * l, b],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, b, -6.0 * l, a],
        ]
    )
    return EI / (l**3 * (1.0 + phi)) * K


def static_solution(
    track: Track,
    load: float,
    load_x: float,
    n_sleepers: int = 121,
    voids: Mapping[int, float] | None = None,
    *,
    subdivide: int = 1,
) -> dict:
    """Static response of a discretely supported rail to a point load.

    Parameters
    ----------
    track : ``kind`` ``"sleeper_spring"`` or ``"ballasted"``; uses ``rail``,
        ``sleeper_spacing`` (L_s), ``k1``, ``k2``, and for ``"ballasted"`` ``k3``, ``k_bs``.
    load : point load [N], downward positive, on the rail at ``x = load_x`` [m].
    n_sleepers : odd; sleeper ``i`` sits at ``x = i L_s``, ``i = -(n-1)/2 .. (n-1)/2``;
        the rail runs from the first to the last sleeper with free ends.
    voids : sleeper index -> loss factor in [0, 1] (k2 of that sleeper times ``1 - loss``).
    subdivide : rail elements per sleeper bay (the elements are exact, so the nodal
        solution does not depend on it; used to check that).

    Returns
    -------
    dict with
      ``x_rail`` (n_nodes,) [m], rail node coordinates (sleepers, load point, subdivisions);
      ``y_rail``, ``psi_rail`` (n_nodes,) [m], [rad]; ``load_node`` int, index of the load
      point in ``x_rail``; ``y_load`` [m], rail deflection under the load;
      ``sleeper_index`` (n_sleepers,) int; ``x_sleeper`` (n_sleepers,) [m];
      ``y_sleeper`` (n_sleepers,) [m]; ``y_ballast`` (n_sleepers,) [m] (zeros for
      ``"sleeper_spring"``: the ground);
      ``pad_force`` (n_sleepers,) [N], ``k1 (y_rail - y_s)`` at each sleeper;
      ``support_force`` (n_sleepers,) [N], ``k2_eff (y_s - y_b)``;
      ``ground_reaction`` (n_sleepers,) [N], ``k3 y_b`` (ballasted) or ``k2_eff y_s``;
      ``ground_reaction_total`` [N], their sum (equals ``load``).
    """
    if track.kind not in ("sleeper_spring", "ballasted"):
        raise ValueError(f"track kind must be 'sleeper_spring' or 'ballasted', got {track.kind!r}")
    if n_sleepers < 3 or n_sleepers % 2 == 0:
        raise ValueError(f"n_sleepers must be odd and >= 3, got {n_sleepers}")
    if subdivide < 1:
        raise ValueError("subdivide must be >= 1")
    voids = dict(voids or {})
    m = (n_sleepers - 1) // 2
    ls = track.sleeper_spacing
    idx = np.arange(-m, m + 1)
    xs = idx * ls
    if not (xs[0] < load_x < xs[-1]):
        raise ValueError(f"load_x = {load_x} m must lie inside ({xs[0]}, {xs[-1]}) m")
    loss = np.zeros(n_sleepers)
    for i, f in voids.items():
        if not -m <= i <= m:
            raise ValueError(f"void at sleeper {i} outside the modelled sleepers -{m}..{m}")
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"loss factor of sleeper {i} must be in [0, 1], got {f}")
        loss[i + m] = f
    k2 = track.k2 * (1.0 - loss)
    ballasted = track.kind == "ballasted"

    # Rail nodes: sleepers, their subdivisions, and the load point (merged if it coincides).
    sub = xs[:-1, None] + ls * np.arange(subdivide)[None, :] / subdivide
    x_rail = np.concatenate([sub.ravel(), xs[-1:]])
    tol = 1e-9 * ls
    j_near = int(np.argmin(np.abs(x_rail - load_x)))
    if abs(x_rail[j_near] - load_x) > tol:
        x_rail = np.sort(np.append(x_rail, load_x))
    load_node = int(np.argmin(np.abs(x_rail - load_x)))
    sleeper_node = np.searchsorted(x_rail, xs - tol)
    assert np.allclose(x_rail[sleeper_node], xs, rtol=0.0, atol=tol)

    n_nodes = x_rail.size
    n_rail = 2 * n_nodes
    dof_s = n_rail + np.arange(n_sleepers)
    dof_b = n_rail + n_sleepers + np.arange(n_sleepers)
    n_dof = n_rail + n_sleepers * (2 if ballasted else 1)

    rows, cols, vals = [], [], []

    def spring(a, b, k):
        """Springs k between DOF arrays a and b (b = -1: ground)."""
        a, b, k = np.broadcast_arrays(np.asarray(a), np.asarray(b), np.asarray(k, float))
        g = b >= 0
        rows.extend([a, a[g]])
        cols.extend([a, b[g]])
        vals.extend([k, -k[g]])
        rows.extend([b[g], b[g]])
        cols.extend([b[g], a[g]])
        vals.extend([k[g], -k[g]])

    rail = track.rail
    ei, gk = rail.EI, rail.kappa_GA
    lengths = np.diff(x_rail)
    for e, le in enumerate(lengths):
        d = np.array([2 * e, 2 * e + 1, 2 * e + 2, 2 * e + 3])
        ke = timoshenko_beam_stiffness(ei, gk, le)
        rows.append(np.repeat(d, 4))
        cols.append(np.tile(d, 4))
        vals.append(ke.ravel())
    spring(2 * sleeper_node, dof_s, track.k1)
    if ballasted:
        spring(dof_s, dof_b, k2)
        spring(dof_b, -np.ones(n_sleepers, int), track.k3)
        spring(dof_b[:-1], dof_b[1:], track.k_bs)
    else:
        spring(dof_s, -np.ones(n_sleepers, int), k2)

    K = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_dof, n_dof)
    )
    f = np.zeros(n_dof)
    f[2 * load_node] = load
    u = spla.spsolve(K, f)

    y_rail = u[0:n_rail:2]
    psi_rail = u[1:n_rail:2]
    y_s = u[dof_s]
    y_b = u[dof_b] if ballasted else np.zeros(n_sleepers)
    support = k2 * (y_s - y_b)
    ground = track.k3 * y_b if ballasted else support
    return {
        "x_rail": x_rail,
        "y_rail": y_rail,
        "psi_rail": psi_rail,
        "load_node": load_node,
        "y_load": float(y_rail[load_node]),
        "sleeper_index": idx,
        "x_sleeper": xs,
        "y_sleeper": y_s,
        "y_ballast": y_b,
        "pad_force": track.k1 * (y_rail[sleeper_node] - y_s),
        "support_force": support,
        "ground_reaction": ground,
        "ground_reaction_total": float(np.sum(ground)),
    }
