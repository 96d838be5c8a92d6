"""Scenario files: TOML -> validated :class:`tmem.model.Scenario`.

A scenario file names every quantity with its unit (``pad_stiffness_N_m``, ``speed_kmh``);
inside tmem everything is SI (see :mod:`tmem.model`). Loading does three things:

1. read the TOML (``tomllib``) and apply ``--set dotted.key=value`` overrides;
2. check every key against the schema below (unknown keys, types, ranges, keys the chosen
   ``kind`` does not use) and fill the defaults;
3. cross-check what no single key can tell: wheels on mesh nodes, voids inside the simulated
   stretch, a Winkler track below its critical speed, a recording interval shorter than the
   passage.

Every failure is a :class:`ScenarioError` naming the dotted key, the file and (best effort)
the line, so that ``tmem run`` can say ``scenarios/x.toml:12: track.pad_stiffness_N_m: must
be > 0, got -3`` and exit with code 2.

Besides the model, loading returns the *resolved* scenario: the same key names as the file,
every default filled in, the speed given as both ``speed_kmh`` and ``speed_mps`` and the
rail's derived shear rigidity and rotary inertia written out. Outputs record it, so a result
says exactly what was simulated.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .config import (ScenarioError, any_value, covers, file_failer, non_negative,
                     read_toml, type_name, unit_interval)
from .config import Table as _BaseTable
from .model import Contact, Irregularity, Numerics, Rail, Scenario, Track, Vehicle, Void

__all__ = ["ScenarioError", "bundled_path", "load_scenario", "scenario_from_dict"]



# ---------------------------------------------------------------------------------------
# Schema: the keys each table may hold. Kinds select subsets (see the readers below).

_TRACK_KINDS = ("ballasted", "sleeper_spring", "winkler")
_VEHICLE_KINDS = ("ten_dof", "wheel", "load")
_CONTACT_KINDS = ("hertz", "linear")
_IRREGULARITY_KINDS = ("none", "sine", "psd", "profile")
_MASS_READINGS = ("as_is", "half")

# scenario key -> Track field; (k1 c1 m_s k2 c2 m_b k3 c3 k_bs c_bs) of Eq. 1a-1d
_TRACK_FIELDS = {
    "pad_stiffness_N_m": "k1",
    "pad_damping_Ns_m": "c1",
    "sleeper_mass_kg": "m_s",
    "ballast_stiffness_N_m": "k2",
    "ballast_damping_Ns_m": "c2",
    "ballast_mass_kg": "m_b",
    "subgrade_stiffness_N_m": "k3",
    "subgrade_damping_Ns_m": "c3",
    "ballast_shear_stiffness_N_m": "k_bs",
    "ballast_shear_damping_Ns_m": "c_bs",
    "winkler_stiffness_N_m2": "winkler_k",
    "winkler_damping_Ns_m2": "winkler_c",
}
_TRACK_KEYS_BY_KIND = {
    "ballasted": [
        "pad_stiffness_N_m", "pad_damping_Ns_m", "sleeper_mass_kg",
        "ballast_stiffness_N_m", "ballast_damping_Ns_m", "ballast_mass_kg",
        "subgrade_stiffness_N_m", "subgrade_damping_Ns_m",
        "ballast_shear_stiffness_N_m", "ballast_shear_damping_Ns_m",
    ],
    "sleeper_spring": [
        "pad_stiffness_N_m", "pad_damping_Ns_m", "sleeper_mass_kg",
        "ballast_stiffness_N_m", "ballast_damping_Ns_m",
    ],
    "winkler": ["winkler_stiffness_N_m2", "winkler_damping_Ns_m2"],
}
_TRACK_COMMON = ["kind", "sleeper_spacing_m", "self_weight", "rail"]
_RAIL_KEYS = [
    "mass_per_length_kg_m", "EI_Nm2", "shear_coefficient", "shear_rigidity_N",
    "rotary_inertia_kg_m", "youngs_modulus_Pa", "poisson_ratio", "density_kg_m3",
]

# scenario key -> Vehicle field
_VEHICLE_FIELDS = {
    "car_mass_kg": "m_c",
    "car_pitch_inertia_kgm2": "I_c",
    "bogie_mass_kg": "m_bogie",
    "bogie_pitch_inertia_kgm2": "I_bogie",
    "wheelset_mass_kg": "m_w",
    "primary_stiffness_N_m": "k_p",
    "primary_damping_Ns_m": "c_p",
    "secondary_stiffness_N_m": "k_s",
    "secondary_damping_Ns_m": "c_s",
    "half_bogie_spacing_m": "l1",
    "half_wheelbase_m": "l2",
    "static_load_N": "static_load",
    "sprung_mass_kg": "sprung_mass",
}
_VEHICLE_KEYS_BY_KIND = {
    "ten_dof": [
        "car_mass_kg", "car_pitch_inertia_kgm2", "bogie_mass_kg", "bogie_pitch_inertia_kgm2",
        "wheelset_mass_kg", "primary_stiffness_N_m", "primary_damping_Ns_m",
        "secondary_stiffness_N_m", "secondary_damping_Ns_m", "half_bogie_spacing_m",
        "half_wheelbase_m", "mass_reading",
    ],
    "wheel": [
        "wheelset_mass_kg", "static_load_N", "sprung_mass_kg",
        "primary_stiffness_N_m", "primary_damping_Ns_m",
    ],
    "load": ["static_load_N"],
}
_ALL_VEHICLE_KEYS = ["kind"] + sorted({k for ks in _VEHICLE_KEYS_BY_KIND.values() for k in ks})

_CONTACT_KEYS = ["kind", "hertz_constant_m_N23", "stiffness_N_m"]
_IRREGULARITY_KEYS = ["kind", "amplitude_m", "wavelength_m", "spectrum", "file",
                      "wavelength_min_m", "wavelength_max_m", "seed", "scale", "roughness"]
_COMPONENT_KEYS = ["spectrum", "file", "wavelength_min_m", "wavelength_max_m", "scale"]
# a profile grid longer than this (points per instance, 8 bytes each) is a unit slip in the
# band or a very long run: refuse rather than fill the memory of a whole batch
MAX_PROFILE_POINTS = 1 << 17
_VOID_KEYS = ["sleeper", "loss", "gap_m"]

# scenario key -> (Numerics field, default)
_NUMERICS_FIELDS = {
    "dt_s": ("dt", 2.0e-5),
    "element_length_m": ("element_length", 0.25),
    "length_ahead_m": ("length_ahead", 15.0),
    "length_behind_m": ("length_behind", 15.0),
    "run_in_m": ("run_in", 15.0),
    # the run-in's first run_in_coarse_s seconds at steps of run_in_coarse_factor dt_s (0:
    # none; a whole number of steps of dt, so that the passage keeps its grid of steps): the
    # run-in only has to let the start transient die out, and a coarser step does that as
    # well; a time, because a batch changes its step at one step for all its instances
    "run_in_coarse_s": ("run_in_coarse", 0.0),
    "run_in_coarse_factor": ("run_in_factor", 1),
    "start_m": ("start", -5.0),
    "passage_m": ("passage", 30.0),
    "record_every": ("record_every", 1),
    "newmark_gamma": ("newmark_gamma", 0.5),
    "newmark_beta": ("newmark_beta", 0.25),
    # absorbing layers beyond both ends of the truncated segment (tmem.rail): 6 m whose damping
    # rate rises to 15000 /s. Measured on the lightly damped section 4.1 track: the 2 kHz
    # contact-force amplitude then changes by < 0.1 % between segment half-lengths 4.5 and 18 m
    # (it changed by 50 % without), and the receptance at the wheel is within 2 % of an infinite
    # track's from 100 Hz to 5 kHz (docs/absorbing_ends.md). 0 for either turns them off.
    "absorbing_length_m": ("absorbing_length", 6.0),
    "absorbing_rate_per_s": ("absorbing_rate", 15000.0),
    # the inertia of each pad's in-element deflection moving through the elements (tmem.rail,
    # "Pads moving through the elements"; docs/model.md, the section of that name):
    # false only to measure what it does
    "in_element_inertia": ("in_element_inertia", True),
}

# tables of a scenario file that another command reads (it removes them before validation)
_OTHER_COMMANDS = {"montecarlo": "tmem montecarlo", "sensitivity": "tmem sensitivity"}

_TOP_KEYS = [
    "name", "speed_kmh", "speed_mps", "track", "vehicle", "contact", "irregularity",
    "voids", "numerics",
]

# Accepted range [low, high] of every numeric key (voids[k] written voids), in the key's unit:
# what a railway engineer would accept for high-speed track and vehicles, wide enough for the
# verification cases. Outside it a value is a typo or a unit slip, and the numbers it would
# give are meaningless (a tiny mass or a huge stiffness cannot be integrated).
RANGES: dict[str, tuple[float, float]] = {
    "speed_kmh": (1.0, 1000.0),  # walking pace to beyond any train
    "speed_mps": (0.25, 280.0),
    # the Winkler track (verification only) is run up to its critical speed, ~1000 m/s
    "winkler.speed_kmh": (1.0, 5400.0),
    "winkler.speed_mps": (0.25, 1500.0),
    "track.sleeper_spacing_m": (0.3, 1.5),
    "track.pad_stiffness_N_m": (1e6, 1e10),  # soft to stiff pads: 20 MN/m .. 1 GN/m
    "track.pad_damping_Ns_m": (0.0, 1e7),
    "track.sleeper_mass_kg": (10.0, 2000.0),  # per rail seat (half a sleeper)
    "track.ballast_stiffness_N_m": (1e6, 1e10),
    "track.ballast_damping_Ns_m": (0.0, 1e7),
    "track.ballast_mass_kg": (10.0, 1e4),
    "track.subgrade_stiffness_N_m": (1e6, 1e10),
    "track.subgrade_damping_Ns_m": (0.0, 1e7),
    "track.ballast_shear_stiffness_N_m": (0.0, 1e10),
    "track.ballast_shear_damping_Ns_m": (0.0, 1e7),
    "track.winkler_stiffness_N_m2": (1e6, 1e10),
    "track.winkler_damping_Ns_m2": (0.0, 1e7),
    "track.rail.mass_per_length_kg_m": (10.0, 200.0),  # light rail to the heaviest sections
    "track.rail.EI_Nm2": (1e5, 1e8),
    "track.rail.shear_coefficient": (0.1, 1.0),
    # up to 1e15 N: a shear-rigid (Euler-Bernoulli) rail in the convergence studies
    "track.rail.shear_rigidity_N": (1e7, 1e15),
    "track.rail.rotary_inertia_kg_m": (1e-3, 10.0),
    "track.rail.youngs_modulus_Pa": (1e10, 1e12),
    "track.rail.poisson_ratio": (0.0, 0.49),
    "track.rail.density_kg_m3": (1000.0, 20000.0),
    "vehicle.car_mass_kg": (1e3, 2e5),
    "vehicle.car_pitch_inertia_kgm2": (1e3, 1e8),
    "vehicle.bogie_mass_kg": (100.0, 2e4),
    "vehicle.bogie_pitch_inertia_kgm2": (10.0, 1e6),
    "vehicle.wheelset_mass_kg": (100.0, 5000.0),
    "vehicle.primary_stiffness_N_m": (1e4, 1e9),
    "vehicle.primary_damping_Ns_m": (0.0, 1e7),
    "vehicle.secondary_stiffness_N_m": (1e4, 1e9),
    "vehicle.secondary_damping_Ns_m": (0.0, 1e7),
    "vehicle.half_bogie_spacing_m": (1.0, 20.0),
    "vehicle.half_wheelbase_m": (0.5, 5.0),
    "vehicle.static_load_N": (1e3, 1e6),  # a light wheel to beyond a 35 t axle
    "vehicle.sprung_mass_kg": (0.0, 1e5),
    "contact.hertz_constant_m_N23": (1e-9, 1e-6),  # G of steel wheels on steel rails ~ 4e-8
    "contact.stiffness_N_m": (1e7, 1e11),
    "irregularity.amplitude_m": (0.0, 0.05),
    "irregularity.wavelength_m": (0.01, 500.0),  # corrugation to long-wave geometry
    "irregularity.wavelength_min_m": (0.01, 500.0),
    "irregularity.wavelength_max_m": (0.01, 500.0),
    "irregularity.roughness.wavelength_min_m": (0.01, 500.0),
    "irregularity.roughness.wavelength_max_m": (0.01, 500.0),
    "irregularity.seed": (0, 2**63 - 1),
    "irregularity.scale": (0.0, 100.0),  # 0 turns the component off; 100: a unit slip
    "irregularity.roughness.scale": (0.0, 100.0),
    "voids.sleeper": (-100000, 100000),
    "voids.loss": (0.0, 1.0),
    "voids.gap_m": (0.0, 0.05),
    "numerics.dt_s": (1e-7, 1e-3),  # also below the explicit part's limit (tmem.stability)
    "numerics.element_length_m": (0.01, 2.0),
    "numerics.length_ahead_m": (1.0, 500.0),
    "numerics.length_behind_m": (1.0, 500.0),
    "numerics.run_in_m": (0.0, 1e4),
    "numerics.run_in_coarse_s": (0.0, 1e3),
    "numerics.run_in_coarse_factor": (1, 100),  # also below the explicit part's limit
    "numerics.start_m": (-1e5, 1e5),
    "numerics.passage_m": (1e-3, 1e5),
    "numerics.record_every": (1, 10**9),
    "numerics.newmark_gamma": (0.5, 1.0),  # >= 1/2: no negative numerical damping
    "numerics.newmark_beta": (0.25, 1.0),  # with beta >= gamma / 2: unconditionally stable
    # absorbing layers: 0 turns them off; a few metres at 1e4-1e5 /s absorb 0.1-5 kHz
    "numerics.absorbing_length_m": (0.0, 100.0),
    "numerics.absorbing_rate_per_s": (0.0, 1e6),
}

# ---------------------------------------------------------------------------------------
# Checks on single values


def _range_problem(key: str, value: float) -> str | None:
    bounds = RANGES.get(re.sub(r"\[\d+\]", "", key))
    if bounds is None or bounds[0] <= value <= bounds[1]:
        return None
    return f"must be in [{bounds[0]:g}, {bounds[1]:g}], got {value:g}"


class _Table(_BaseTable):
    """A scenario table: :class:`tmem.config.Table` with the plausible ranges of
    ``RANGES`` checked on every number and integer the file gives."""

    def range_problem(self, key: str, value: float) -> str | None:
        return _range_problem(key, value)


# ---------------------------------------------------------------------------------------
# Tables


def _read_rail(table: _Table) -> tuple[Rail, dict]:
    table.known(_RAIL_KEYS)
    rho_A = table.number("mass_per_length_kg_m")
    EI = table.number("EI_Nm2")
    kappa = table.number("shear_coefficient")
    E = table.number("youngs_modulus_Pa", 2.1e11)
    nu = table.number("poisson_ratio", 0.3, lambda v: None if -1.0 < v < 0.5 else f"must be in (-1, 0.5), got {v:g}")
    rho = table.number("density_kg_m3", 7850.0)
    # Only rho*A and E*I are given in the paper (docs/model.md, "Readings of the source
    # paper"): the cross-section follows from steel's E and rho, the shear modulus from nu.
    area = rho_A / rho  # [m^2]
    inertia = EI / E  # second moment of area [m^4]
    G = E / (2.0 * (1.0 + nu))  # shear modulus [Pa]
    GA = table.number("shear_rigidity_N", G * area)  # [N], G*A unless given
    rho_I = table.number("rotary_inertia_kg_m", rho * inertia)  # [kg m], rho*I unless given
    resolved = {
        "mass_per_length_kg_m": rho_A,
        "EI_Nm2": EI,
        "shear_coefficient": kappa,
        "shear_rigidity_N": GA,
        "rotary_inertia_kg_m": rho_I,
        "youngs_modulus_Pa": E,
        "poisson_ratio": nu,
        "density_kg_m3": rho,
    }
    return Rail(rho_A=rho_A, EI=EI, kappa_GA=kappa * GA, rho_I=rho_I), resolved


def _read_track(table: _Table) -> tuple[Track, dict]:
    all_keys = _TRACK_COMMON + list(_TRACK_FIELDS) + ["tensionless_ballast"]
    table.known(all_keys)
    kind = table.choice("kind", _TRACK_KINDS)
    spacing = table.number("sleeper_spacing_m", 0.6)
    values: dict[str, float] = {}
    for name in _TRACK_KEYS_BY_KIND[kind]:
        if name == "winkler_damping_Ns_m2":
            values[name] = table.number(name, 0.0, non_negative)
        elif name == "ballast_shear_stiffness_N_m" or "damping" in name:  # may be zero
            values[name] = table.number(name, check=non_negative)
        else:
            values[name] = table.number(name)
    tensionless = False
    if kind != "winkler":
        tensionless = table.boolean("tensionless_ballast", False)
    self_weight = table.boolean("self_weight", False)
    if tensionless and not self_weight:
        # ballast that cannot pull lets a lifted sleeper go; only gravity brings it back:
        # on a weightless track lifted sleepers (and the rail on them) drift away for good
        raise table.fail(table.key("tensionless_ballast"),
                         "tensionless ballast needs the track's weight: set track.self_weight = "
                         "true (on a weightless track a lifted sleeper has nothing to bring it "
                         "back and drifts away)")

    if "rail" not in table.data:
        raise table.fail(table.key("rail"), "required table [track.rail] is missing")
    rail_table = _Table(table.data["rail"], table.key("rail"), table.fail)
    rail, rail_resolved = _read_rail(rail_table)

    used = _TRACK_COMMON + _TRACK_KEYS_BY_KIND[kind] + ([] if kind == "winkler" else ["tensionless_ballast"])
    table.read.update(used)
    table.finish(f'track kind "{kind}"')

    track = Track(
        kind=kind,
        rail=rail,
        sleeper_spacing=spacing,
        tensionless_ballast=tensionless,
        self_weight=self_weight,
        **{_TRACK_FIELDS[name]: v for name, v in values.items()},
    )
    resolved = dict(table.resolved)
    resolved["rail"] = rail_resolved
    return track, resolved


def _read_vehicle(table: _Table) -> tuple[Vehicle, dict]:
    table.known(_ALL_VEHICLE_KEYS)
    kind = table.choice("kind", _VEHICLE_KINDS)
    fields: dict[str, Any] = {}
    if kind == "ten_dof":
        for name in _VEHICLE_KEYS_BY_KIND["ten_dof"]:
            if name == "mass_reading":
                # The vehicle module applies the "half" reading (tmem.model.Vehicle docstring).
                fields["mass_reading"] = table.choice(name, _MASS_READINGS, "as_is")
            elif "damping" in name:
                fields[_VEHICLE_FIELDS[name]] = table.number(name, check=non_negative)
            else:
                fields[_VEHICLE_FIELDS[name]] = table.number(name)
        unused_by = 'vehicle kind "ten_dof"'
    elif kind == "wheel":
        fields["m_w"] = table.number("wheelset_mass_kg")
        fields["static_load"] = table.number("static_load_N")
        fields["sprung_mass"] = table.number("sprung_mass_kg", 0.0, non_negative)
        if fields["sprung_mass"] > 0:
            fields["k_p"] = table.number("primary_stiffness_N_m")
            fields["c_p"] = table.number("primary_damping_Ns_m", check=non_negative)
            unused_by = 'vehicle kind "wheel"'
        else:
            unused_by = 'vehicle kind "wheel" without a sprung mass (sprung_mass_kg = 0)'
    else:
        fields["static_load"] = table.number("static_load_N")
        unused_by = 'vehicle kind "load"'
    table.finish(unused_by)
    return Vehicle(kind=kind, **fields), dict(table.resolved)


def _read_contact(table: _Table) -> tuple[Contact, dict]:
    table.known(_CONTACT_KEYS)
    kind = table.choice("kind", _CONTACT_KINDS, "hertz")
    G = table.number("hertz_constant_m_N23", 4.27e-8)
    k_H = table.number("stiffness_N_m", 1.4e9)
    return Contact(kind=kind, G=G, k_H=k_H), dict(table.resolved)


def _read_component(table: _Table, base_dir: Path, spectra: Sequence[str]):
    """One spectral component of a ``psd`` profile: spectrum (a table from ``file`` next to
    the scenario), band and scale (tmem.irregularity.Component)."""
    from .irregularity import Component, read_octave_table, read_psd_table

    name = table.choice("spectrum", spectra)
    rows: tuple = ()
    if name in ("table", "octave_table"):
        path = base_dir / table.string("file")
        rows = (read_psd_table if name == "table" else read_octave_table)(path, table.key("file"))
    lam_min = table.number("wavelength_min_m")
    lam_max = table.number("wavelength_max_m")
    if not lam_max > lam_min:
        raise table.fail(table.key("wavelength_max_m"),
                         f"must be > wavelength_min_m ({lam_min:g}), got {lam_max:g}")
    scale = table.number("scale", 1.0, non_negative)
    if rows:
        lo, hi = 2 * math.pi / lam_max, 2 * math.pi / lam_min
        if not rows[0][0] <= lo * (1 + 1e-9) or not rows[-1][0] >= hi * (1 - 1e-9):
            raise table.fail(table.key("file"), f"the table spans {rows[0][0]:.4g}.."
                             f"{rows[-1][0]:.4g} rad/m, not the band {lo:.4g}..{hi:.4g} rad/m "
                             "(wavelength_max_m .. wavelength_min_m)")
    return Component("table" if rows else name, lam_min, lam_max, scale, rows)


def _read_irregularity(table: _Table, base_dir: Path) -> tuple[Irregularity, dict]:
    from .irregularity import SPECTRA, read_profile

    table.known(_IRREGULARITY_KEYS)
    kind = table.choice("kind", _IRREGULARITY_KINDS, "none")
    if kind == "sine":
        amplitude = table.number("amplitude_m")
        wavelength = table.number("wavelength_m")
        table.finish('irregularity kind "sine"')
        return Irregularity(kind, amplitude, wavelength), dict(table.resolved)
    if kind == "psd":
        main = _read_component(table, base_dir, SPECTRA)
        seed = table.integer("seed", 0, minimum=0)
        components = [main]
        resolved = dict(table.resolved)
        if "roughness" in table.data:
            table.read.add("roughness")
            sub = _Table(table.data["roughness"], table.key("roughness"), table.fail)
            sub.known(_COMPONENT_KEYS)
            components.append(_read_component(sub, base_dir, SPECTRA + ("octave_table",)))
            resolved["roughness"] = dict(sub.resolved)
        table.finish('irregularity kind "psd"')
        return Irregularity(kind, components=tuple(components), seed=seed,
                            source=table.data.get("file", "")), resolved
    if kind == "profile":
        path = base_dir / table.string("file")
        x, z = read_profile(path, table.key("file"))
        scale = table.number("scale", 1.0, non_negative)
        table.finish('irregularity kind "profile"')
        return Irregularity(kind, profile_x=x, profile_z=z, scale=scale,
                            source=str(path)), dict(table.resolved)
    table.finish('irregularity kind "none"')
    return Irregularity(kind), dict(table.resolved)


def _read_voids(data: Any, fail) -> tuple[tuple[Void, ...], list[dict]]:
    if data is None:
        return (), []
    if not isinstance(data, list):
        raise fail("voids", f"expected an array of tables ([[voids]]), got {type_name(data)}")
    voids: list[Void] = []
    resolved: list[dict] = []
    seen: dict[int, int] = {}
    for k, entry in enumerate(data):
        table = _Table(entry, f"voids[{k}]", fail)
        table.known(_VOID_KEYS)
        sleeper = table.integer("sleeper")
        loss = table.number("loss", 1.0, unit_interval)
        gap = table.number("gap_m", 0.0, non_negative)
        if sleeper in seen:
            raise fail(table.key("sleeper"), f"sleeper {sleeper} already has a void (voids[{seen[sleeper]}])")
        seen[sleeper] = k
        voids.append(Void(sleeper=sleeper, loss=loss, gap=gap))
        resolved.append(dict(table.resolved))
    return tuple(voids), resolved


def _read_numerics(table: _Table) -> tuple[Numerics, dict]:
    table.known(list(_NUMERICS_FIELDS))
    fields: dict[str, Any] = {}
    for name, (field_name, default) in _NUMERICS_FIELDS.items():
        if name == "record_every":
            fields[field_name] = table.integer(name, default, minimum=1)
        elif name in ("run_in_m", "run_in_coarse_s"):
            fields[field_name] = table.number(name, default, non_negative)
        elif name == "run_in_coarse_factor":  # used when run_in_coarse_s > 0
            if name in table.data and "run_in_coarse_s" not in table.data:
                raise table.fail(table.key(name),
                                 "run_in_coarse_factor sets the step of the run-in's coarse part: "
                                 "give its duration too, numerics.run_in_coarse_s (a time: a batch "
                                 "changes its step at one step for all its instances)")
            fields[field_name] = table.integer(name, default, minimum=1)
        elif name == "start_m":
            fields[field_name] = table.number(name, default, any_value)
        elif name in ("absorbing_length_m", "absorbing_rate_per_s"):
            fields[field_name] = table.number(name, default, non_negative)
        elif name == "in_element_inertia":
            fields[field_name] = table.boolean(name, default)
        else:
            fields[field_name] = table.number(name, default)
    return Numerics(**fields), dict(table.resolved)


# ---------------------------------------------------------------------------------------
# Cross-checks


def _wheel_offsets(vehicle: Vehicle) -> list[float]:
    """Distances [m] of the wheels behind the front wheel (tmem.model conventions)."""
    if vehicle.kind == "ten_dof":
        l1, l2 = vehicle.l1, vehicle.l2
        return [2 * l2, 2 * l1, 2 * l1 + 2 * l2]
    return []


def _written(data: dict, fail, *keys: str) -> str:
    """The first of the dotted ``keys`` that a ``--set`` override gives, else that the input
    gives, else the first: an error about several keys names one the user wrote."""
    overridden = getattr(fail, "overridden", ())
    for key in keys:
        if any(covers(o, key) for o in overridden):
            return key
    for key in keys:
        node: Any = data
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if node is not None:
            return key
    return keys[0]


# the keys that set each explicit sub-system's stability limit (tmem.stability)
_SUBSYSTEM_KEYS = {
    "sleeper on pad and ballast": ("track.sleeper_mass_kg", "track.pad_stiffness_N_m"),
    "ballast mass on ballast, subgrade and shear": ("track.ballast_mass_kg",),
    "wheel on suspension and Hertz contact": ("vehicle.wheelset_mass_kg",
                                              "contact.hertz_constant_m_N23"),
    "vehicle body on its suspension": ("vehicle.bogie_mass_kg", "vehicle.car_mass_kg"),
    "rail under a pad": ("numerics.element_length_m", "track.pad_damping_Ns_m",
                         "track.pad_stiffness_N_m", "track.rail.mass_per_length_kg_m"),
}


def _cross_check(sc: Scenario, speed_key: str, fail, data: dict) -> None:
    num = sc.numerics
    h = num.element_length

    if num.newmark_beta < num.newmark_gamma / 2.0:
        raise fail(_written(data, fail, "numerics.newmark_beta", "numerics.newmark_gamma"),
                   f"newmark_beta = {num.newmark_beta:g} is below newmark_gamma / 2 = "
                   f"{num.newmark_gamma / 2.0:g}: the rail's Newmark scheme would be only "
                   "conditionally stable")

    # The moving mesh has a node at every wheel, so every offset is a whole number of elements.
    for offset in _wheel_offsets(sc.vehicle):
        n = offset / h
        if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)):
            raise fail(
                "numerics.element_length_m",
                f"{h:g} m does not divide the wheel offset {offset:g} m "
                "(2*half_wheelbase_m, 2*half_bogie_spacing_m and their sum must be whole "
                "numbers of elements: every wheel sits on a node)",
            )

    if sc.voids and not sc.track.has_sleepers:
        raise fail("voids", 'voids need sleepers: not allowed on track kind "winkler"')

    wheelbase = sum(_wheel_offsets(sc.vehicle)[-1:])  # front to last wheel [m]
    # The run starts from static equilibrium on fully supported track at x = start - run_in,
    # so every void must still be ahead of the truncated segment then; the front wheel must
    # meet it after recording begins and the last wheel must pass it before recording ends.
    if num.absorbing_length > 0 and num.absorbing_rate > 0 and num.absorbing_length < 4 * h * (1 - 1e-9):
        raise fail(
            "numerics.absorbing_length_m",
            f"{num.absorbing_length:g} m is shorter than four elements ({4 * h:g} m): an absorbing "
            "layer needs room to grade its damping (0 turns the layers off)",
        )
    # (a void may lie in the absorbing layer ahead: the static start includes it exactly, and
    # the layer is far from the wheels and damped)
    segment_front = num.start - num.run_in + num.length_ahead
    last_start = num.start + num.passage - wheelbase
    for k, void in enumerate(sc.voids):
        x = void.sleeper * sc.track.sleeper_spacing
        key = f"voids[{k}].sleeper"
        if not x > segment_front:
            raise fail(
                key,
                f"void at x = {x:g} m is not ahead of the truncated segment when the run starts "
                f"(its front is at start_m - run_in_m + length_ahead_m = {segment_front:g} m): "
                "increase numerics.run_in_m or decrease numerics.start_m",
            )
        if x < num.start:
            raise fail(
                key,
                f"void at x = {x:g} m is behind the front wheel when recording starts "
                f"(start_m = {num.start:g} m): decrease numerics.start_m (and lengthen "
                "numerics.passage_m to match)",
            )
        if x > last_start:
            raise fail(
                key,
                f"void at x = {x:g} m is not crossed by every wheel while recording (the last "
                f"wheel reaches start_m + passage_m - wheelbase = {last_start:g} m): increase "
                "numerics.passage_m",
            )

    irr = sc.irregularity
    if irr.gridded:
        from .irregularity import grid_spacing, run_stretch

        first, last = run_stretch(num.start - num.run_in, num.run_in + num.passage, wheelbase)
        if irr.kind == "profile":
            if irr.profile_x[0] > first or irr.profile_x[-1] < last:
                raise fail("irregularity.file",
                           f"{irr.source}: the profile spans x = {irr.profile_x[0]:g}.."
                           f"{irr.profile_x[-1]:g} m, the wheels cover {first:g}..{last:g} m "
                           "(start_m - run_in_m - wheelbase .. start_m + passage_m, 1 m "
                           "margin): give a longer profile")
        dx = grid_spacing(irr)
        points = (last - first) / dx
        if points > MAX_PROFILE_POINTS:
            raise fail(_written(data, fail, "irregularity.roughness.wavelength_min_m",
                                "irregularity.wavelength_min_m", "irregularity.file",
                                "numerics.passage_m"),
                       f"the profile grid would hold {points:.0f} points per instance "
                       f"(spacing {dx:.3g} m over {last - first:.4g} m), more than "
                       f"{MAX_PROFILE_POINTS}: raise the shortest wavelength or shorten the run")

    if sc.track.kind == "winkler" and sc.track.winkler_c == 0.0:
        from .analytic.winkler import critical_speed

        v_cr = critical_speed(sc.track.rail, sc.track.winkler_k)
        if sc.speed >= v_cr:
            shown = f"{v_cr * 3.6:.6g} km/h" if speed_key == "speed_kmh" else f"{v_cr:.6g} m/s"
            raise fail(
                speed_key,
                f"at or above the critical speed {shown} of an undamped Winkler track there is "
                "no steady state: lower the speed or set track.winkler_damping_Ns_m2 > 0",
            )

    from .stability import explicit_dt_limit

    dt_max, subsystem = explicit_dt_limit(sc)
    if num.dt > dt_max:
        raise fail(
            _written(data, fail, "numerics.dt_s", *_SUBSYSTEM_KEYS.get(subsystem, ())),
            f"dt_s = {num.dt:g} s is beyond the stability limit {dt_max:.3g} s of the explicit "
            f"part of the scheme (set by the {subsystem}): use numerics.dt_s <= {dt_max:.3g}",
        )
    if sc.coarse_run_in and sc.coarse_length >= num.run_in - sc.step_length:
        raise fail(
            _written(data, fail, "numerics.run_in_coarse_s", "numerics.run_in_m", speed_key),
            f"the run-in's coarse part ({sc.coarse_steps} steps of {sc.run_in_dt:g} s) covers "
            f"{sc.coarse_length:.4g} m at {sc.speed * 3.6:.4g} km/h, not less than run_in_m = "
            f"{num.run_in:g} m: shorten numerics.run_in_coarse_s (at most "
            f"{num.run_in / sc.speed:.3g} s at this speed) or lengthen numerics.run_in_m",
        )
    if sc.coarse_run_in and sc.run_in_dt > dt_max:
        raise fail(
            _written(data, fail, "numerics.run_in_coarse_factor", "numerics.dt_s",
                     *_SUBSYSTEM_KEYS.get(subsystem, ())),
            f"the run-in's coarse step, run_in_coarse_factor {num.run_in_factor} x dt_s = "
            f"{sc.run_in_dt:g} s, is beyond the stability limit {dt_max:.3g} s of the explicit "
            f"part of the scheme (set by the {subsystem}): use numerics.run_in_coarse_factor <= "
            f"{max(1, int(dt_max / num.dt))}",
        )

    from .budget import check_budget

    problem = check_budget(sc)
    if problem:
        raise fail(_written(data, fail, "numerics.passage_m", "numerics.record_every", "numerics.dt_s",
                            speed_key, "numerics.run_in_m", "numerics.element_length_m"), problem)

    n_passage = sc.passage_steps
    if not num.record_every < n_passage:
        raise fail(
            _written(data, fail, "numerics.record_every", "numerics.passage_m", "numerics.dt_s"),
            f"{num.record_every} is not below the {n_passage:.6g} steps of the passage "
            "(passage_m / (speed * dt_s)): nothing would be recorded",
        )


# ---------------------------------------------------------------------------------------
# Entry points


def _build(data: dict, default_name: str, fail, base_dir: Path = Path(".")
           ) -> tuple[Scenario, dict]:
    top = _Table(data, "", fail)
    for table, command in _OTHER_COMMANDS.items():
        if table in data:
            raise fail(table, f"a [{table}] table belongs to {command}: this scenario is run "
                       f"with `{command} FILE`")
    top.known(_TOP_KEYS)
    name = top.string("name", default_name)

    has_kmh, has_mps = "speed_kmh" in data, "speed_mps" in data
    if has_kmh and has_mps:
        raise fail("speed_mps", "give exactly one of speed_kmh and speed_mps, not both")
    if not (has_kmh or has_mps):
        raise fail("speed_kmh", "required key is missing (give speed_kmh or speed_mps)")
    speed_key = "speed_kmh" if has_kmh else "speed_mps"
    track_kind = data["track"].get("kind") if isinstance(data.get("track"), dict) else None
    speed_value = top.number(speed_key, range_key=f"winkler.{speed_key}" if track_kind == "winkler"
                             else None)
    speed = speed_value / 3.6 if has_kmh else speed_value  # [m/s]

    for section in ("track", "vehicle"):
        if section not in data:
            raise fail(section, f"required table [{section}] is missing")
    track, track_r = _read_track(_Table(data["track"], "track", fail))
    vehicle, vehicle_r = _read_vehicle(_Table(data["vehicle"], "vehicle", fail))
    # [contact] is validated for every vehicle; a moving "load" simply has no contact law.
    contact, contact_r = _read_contact(_Table(data.get("contact"), "contact", fail))
    irregularity, irregularity_r = _read_irregularity(
        _Table(data.get("irregularity"), "irregularity", fail), base_dir)
    voids, voids_r = _read_voids(data.get("voids"), fail)
    numerics, numerics_r = _read_numerics(_Table(data.get("numerics"), "numerics", fail))

    scenario = Scenario(
        name=name,
        speed=speed,
        track=track,
        vehicle=vehicle,
        contact=contact,
        irregularity=irregularity,
        voids=voids,
        numerics=numerics,
    )
    _cross_check(scenario, speed_key, fail, data)
    resolved = {
        "name": name,
        "speed_kmh": speed * 3.6,
        "speed_mps": speed,
        "track": track_r,
        "vehicle": vehicle_r,
        "contact": contact_r,
        "irregularity": irregularity_r,
        "voids": voids_r,
        "numerics": numerics_r,
    }
    return scenario, resolved


def _default_name(source: str) -> str:
    return "scenario" if source.startswith("<") else Path(source).stem


def scenario_from_dict(data: dict, source: str = "<dict>") -> tuple[Scenario, dict]:
    """Validate a scenario given as a dict of the file's structure (what ``tomllib`` returns).

    Returns the model and the resolved dict (defaults filled, speed in both units, derived
    rail constants). Raises :class:`ScenarioError` with ``file = source`` and no line.
    """

    def fail(key: str, message: str) -> ScenarioError:
        return ScenarioError(key, message, source, None)

    base_dir = Path(".") if source.startswith("<") else Path(source).parent
    return _build(copy.deepcopy(data), _default_name(source), fail, base_dir)


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> tuple[Scenario, dict]:
    """Load a scenario file, apply ``--set`` overrides (``"dotted.key=value"``, the value read
    as a TOML value, else as a bare string) and validate the result.

    Returns the model and the resolved dict. Raises :class:`ScenarioError`: for a key that came
    from an override ``file`` is ``"--set"``; otherwise the path and, best effort, the line.
    """
    path = Path(path)
    data, text = read_toml(path)
    fail, _ = file_failer(data, str(path), text, overrides)
    return _build(data, path.stem, fail, path.parent)


def bundled_path(name: str) -> Path:
    """A scenario file shipped with tmem (installed as package data ``tmem.scenarios``, or
    ``scenarios/`` of a source checkout)."""
    try:
        from importlib.resources import files

        path = Path(str(files("tmem.scenarios") / name))
        if path.exists():
            return path
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parent.parent / "scenarios" / name


