"""Scenario files written by tmem: a commented template (``tmem init``) and TOML text of a
resolved scenario (the ``scenario`` of an output file's ``tmem`` metadata).

The template is a bundled scenario resolved (every key written, defaults filled), with the
accepted range of every numeric key (``tmem.scenario.RANGES``) as a comment, so that it
validates as written and shows what can be changed.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

__all__ = ["TEMPLATE_SOURCE", "to_toml", "scenario_template"]

TEMPLATE_SOURCE = "paper_4_2_case1.toml"  # the bundled scenario a template starts from

# derived from other keys when the file gives those (tmem.scenario._read_rail)
_DERIVED = {"track.rail.shear_rigidity_N": "track.rail.youngs_modulus_Pa",
            "track.rail.rotary_inertia_kg_m": "track.rail.youngs_modulus_Pa"}

_NOTES = {
    "name": "shown in the outputs",
    "speed_kmh": "train speed [km/h] (or give speed_mps instead)",
    "track.kind": '"ballasted" (three layers, as here), "sleeper_spring" or "winkler" '
                  '(scenarios/winkler.toml)',
    "track.tensionless_ballast": "true: the ballast does not hold a sleeper that lifts",
    "track.self_weight": "true: rail, sleepers and ballast under gravity",
    "track.rail.youngs_modulus_Pa": "with poisson_ratio and density_kg_m3: the shear rigidity "
                                    "and rotary inertia (or give shear_rigidity_N and "
                                    "rotary_inertia_kg_m)",
    "vehicle.kind": '"ten_dof" (car body, two bogies, four wheelsets), "wheel" or "load"',
    "vehicle.mass_reading": '"as_is" or "half" (docs/model.md, "Readings of the source paper")',
    "contact.kind": '"hertz" (nonlinear, the wheel may lose contact) or "linear"',
    "contact.stiffness_N_m": "of the linear contact",
    "irregularity.kind": '"none", "sine" (with amplitude_m and wavelength_m), "psd" (a random '
                         'profile: spectrum = "german_low", "german_high", "fra_class_1".."6" '
                         'or "table" with file, wavelength_min_m, wavelength_max_m, seed, scale; '
                         'optional [irregularity.roughness]) or "profile" (a measured x_m,z_m '
                         'CSV: file, scale); docs/irregularity.md',
    "numerics.in_element_inertia": "true: the inertia of each pad's deflection inside its "
                                   "element as the pads move through the mesh "
                                   '(docs/model.md, "Pads moving through the elements"); '
                                   "false only to measure what it does",
    "voids": "one [[voids]] table per hanging sleeper: sleeper index (x = index * spacing), "
             "loss of support 0..1, gap_m before the sleeper meets its ballast",
}


def _literal(value: Any) -> str:
    from .api import toml_literal

    return toml_literal(value)


def _line(key: str, value: Any, ranges: dict) -> str:
    """``key = value``: a note on the line above, the accepted range after it."""
    name = key.rsplit(".", 1)[-1]
    text = f"{name} = {_literal(value)}"
    if key in ranges:
        lo, hi = ranges[key]
        text += f"  # accepted {lo:g} .. {hi:g}"
    return f"{_note(key)}\n{text}" if key in _NOTES else text


def _note(key: str) -> str:
    return "\n".join("# " + line for line in textwrap.wrap(_NOTES[key], 88))


def to_toml(data: dict, ranges: dict | None = None, prefix: str = "") -> str:
    """``data`` (a scenario dict: tables of scalars and lists, ``voids`` a list of tables)
    as TOML text; with ``ranges`` (dotted key -> (low, high)) each numeric key carries its
    accepted range as a comment."""
    ranges = ranges or {}
    scalars = {k: v for k, v in data.items()
               if not isinstance(v, dict) and not (isinstance(v, list) and v and
                                                    all(isinstance(x, dict) for x in v))}
    lines = [_line(prefix + k, v, ranges) for k, v in scalars.items()]
    for k, v in data.items():
        if k in scalars:
            continue
        key = prefix + k
        if isinstance(v, dict):
            lines += ["", f"[{key}]", to_toml(v, ranges, key + ".").strip("\n")]
        else:  # an array of tables
            if key in _NOTES:
                lines += ["", _note(key)]
            for item in v:
                lines += ["", f"[[{key}]]", to_toml(item, ranges, key + ".").strip("\n")]
    return "\n".join(lines).replace("\n\n\n", "\n\n") + "\n"


def scenario_template(name: str, source: str = TEMPLATE_SOURCE) -> str:
    """The text of a commented scenario file named ``name``: the bundled scenario
    ``source`` resolved, every key written with its accepted range."""
    from .io.metadata import scenario_keys
    from .scenario import RANGES, bundled_path, load_scenario

    _, resolved = load_scenario(bundled_path(source))
    data = scenario_keys(resolved)
    data["name"] = name
    rail = data.get("track", {}).get("rail", {})
    for key, given in _DERIVED.items():
        if given.rsplit(".", 1)[1] in rail:
            rail.pop(key.rsplit(".", 1)[1], None)
    header = [
        f"# {name}: a tmem scenario, written by `tmem init` from the bundled {source}",
        "# (the source paper's section 4.2, case 1: one hanging sleeper, 10-DOF vehicle, ballasted",
        "# track, 320 km/h; docs/model.md gives the model and every reading of the paper).",
        "#",
        "# Every key is written with its value; the comments give the accepted range. Units are",
        "# in the key names, SI throughout (only the speed also in km/h); downward displacement",
        "# and force are positive. Check it, and what the run needs, with",
        f"#   tmem run {name}.toml --dry-run",
        "# and change any key for one run with --set, e.g. --set speed_kmh=300.",
        "",
        "",
    ]
    return "\n".join(header) + to_toml(data, RANGES)


def write_template(path: Path, name: str, force: bool = False) -> Path:
    """Write :func:`scenario_template` to ``path``; FileExistsError if it exists and not
    ``force``."""
    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(path)
    from .io.files import atomic_write_text

    atomic_write_text(path, scenario_template(name))
    return path
