"""The physical model: immutable parameter sets for rail, track, vehicle, contact, voids.

Conventions (used everywhere in tmem):

* SI units inside; ``speed_kmh`` only at the edges (scenario files, CLI).
* Vertical displacement is **positive downward**; forces pushing down are positive.
* Fixed-track coordinate ``x`` [m]: sleeper ``i`` sits at ``x_i = i * sleeper_spacing``;
  sleeper 0 is the *reference sleeper* against which void indices are counted.
* Train position ``s(t)`` [m] is the ``x`` of the front wheel. The moving coordinate is
  ``r = x - s(t)``: wheel ``j`` sits at ``r_j = -wheel_offset_j`` (front wheel at ``r = 0``).

The equations are those of the source paper (Eq. 1a-1d for the track, Eq. 2a for the vehicle);
see ``tmem.rail`` for the moving-frame discretisation and ``tmem.engine`` for the integrator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

GRAVITY = 9.81  # [m/s^2]


@dataclass(frozen=True)
class Rail:
    """Timoshenko rail. ``rho_A`` [kg/m], ``EI`` [N m^2], ``kappa_GA`` [N] (shear
    coefficient times shear rigidity), ``rho_I`` [kg m] (rotary inertia per length)."""

    rho_A: float
    EI: float
    kappa_GA: float
    rho_I: float


@dataclass(frozen=True)
class Track:
    """Track below the rail.

    kind
        ``"ballasted"``: rail pad (k1, c1) -> sleeper (m_s) -> ballast (k2, c2) -> ballast
        mass (m_b) -> subgrade (k3, c3) -> ground, ballast masses coupled by shear
        (k_bs, c_bs) on ``2 y_b,i - y_b,i-1 - y_b,i+1`` (Eq. 1a-1d, Table 3).
        ``"sleeper_spring"``: pad -> sleeper -> spring/damper (k2, c2) to rigid ground
        (the paper's section 4.1, Table 1).
        ``"winkler"``: continuous damped Winkler foundation (``winkler_k`` [N/m^2],
        ``winkler_c`` [N s/m^2]) under the rail; no sleepers (verification only).
    tensionless_ballast
        If true, every sleeper's ballast support (k2, c2) carries compression only.
    self_weight
        If true, gravity acts on rail, sleepers and ballast masses (a hanging sleeper then
        hangs on the rail); if false the track is weightless and only the vehicle is loaded.
    """

    kind: str
    rail: Rail
    sleeper_spacing: float = 0.6  # L_s [m]
    k1: float = 0.0  # pad stiffness [N/m]
    c1: float = 0.0  # pad damping [N s/m]
    m_s: float = 0.0  # sleeper mass (per rail seat) [kg]
    k2: float = 0.0  # ballast (or sleeper-ground) stiffness [N/m]
    c2: float = 0.0  # ballast damping [N s/m]
    m_b: float = 0.0  # ballast mass [kg]
    k3: float = 0.0  # subgrade stiffness [N/m]
    c3: float = 0.0  # subgrade damping [N s/m]
    k_bs: float = 0.0  # ballast shear stiffness [N/m]
    c_bs: float = 0.0  # ballast shear damping [N s/m]
    winkler_k: float = 0.0  # [N/m^2]
    winkler_c: float = 0.0  # [N s/m^2]
    tensionless_ballast: bool = False
    self_weight: bool = False

    @property
    def has_sleepers(self) -> bool:
        return self.kind != "winkler"

    @property
    def has_ballast_mass(self) -> bool:
        return self.kind == "ballasted"


@dataclass(frozen=True)
class Vehicle:
    """Vehicle on one rail.

    kind
        ``"ten_dof"``: car body (bounce, pitch), two bogies (bounce, pitch), four wheelsets
        (Table 2). ``mass_reading`` says how Table 2 is read: ``"as_is"`` (the masses and
        suspensions load one rail as given: static wheel load = total weight / 4) or
        ``"half"`` (Table 2 is the whole vehicle; one rail carries half of every mass,
        inertia, stiffness and damping: static wheel load = total weight / 8).
        ``"wheel"``: one wheel of mass ``m_w`` with static contact force ``static_load``
        [N] (its own weight included); with ``sprung_mass > 0`` a mass on a primary
        suspension (k_p, c_p) above it carries the rest of the static load.
        ``"load"``: a constant force ``static_load`` moving along the rail (no mass, no
        contact law), for the continuous-foundation verification.
    """

    kind: str
    m_c: float = 0.0  # car body mass [kg]
    I_c: float = 0.0  # car body pitch inertia [kg m^2]
    m_bogie: float = 0.0  # bogie mass [kg]
    I_bogie: float = 0.0  # bogie pitch inertia [kg m^2]
    m_w: float = 0.0  # wheel(set) mass [kg]
    k_p: float = 0.0  # primary suspension stiffness (per wheel) [N/m]
    c_p: float = 0.0  # primary suspension damping [N s/m]
    k_s: float = 0.0  # secondary suspension stiffness (per bogie) [N/m]
    c_s: float = 0.0  # secondary suspension damping [N s/m]
    l1: float = 0.0  # half distance between bogie centres [m]
    l2: float = 0.0  # half wheelbase of a bogie [m]
    mass_reading: str = "as_is"
    static_load: float = 0.0  # [N], kinds "wheel" and "load"
    sprung_mass: float = 0.0  # [kg], kind "wheel"


@dataclass(frozen=True)
class Contact:
    """Wheel-rail contact: ``"hertz"``: F = (delta / G)^(3/2) for delta > 0, else 0
    (G [m/N^(2/3)]); ``"linear"``: F = k_H delta for delta > 0, else 0 (k_H [N/m]).
    delta = y_wheel - y_rail(at wheel) - roughness; the wheel may lose contact."""

    kind: str = "hertz"
    G: float = 4.27e-8
    k_H: float = 1.4e9


@dataclass(frozen=True)
class Irregularity:
    """Vertical rail profile z(x) fixed to the track [m], downward positive (a dip is
    positive: the wheel follows it down). ``kind``:

    ``"none"``
        smooth rail;
    ``"sine"``
        z(x) = amplitude * sin(2 pi x / wavelength);
    ``"psd"``
        a stationary Gaussian realisation (``tmem.irregularity``) of ``components``
        (a spectrum and band each; the second, if any, short-wave rail roughness) drawn
        from ``seed``;
    ``"profile"``
        a measured profile, the points (``profile_x``, ``profile_z``) [m] scaled by
        ``scale``, read from ``source``.
    """

    kind: str = "none"
    amplitude: float = 0.0
    wavelength: float = 1.0
    components: tuple = ()  # tmem.irregularity.Component, kind "psd"
    seed: int = 0
    scale: float = 1.0  # kind "profile" (kind "psd": each component has its own)
    profile_x: tuple[float, ...] = ()
    profile_z: tuple[float, ...] = ()
    source: str = ""  # the file read (kinds "profile" and "psd" with a table), for messages

    @property
    def gridded(self) -> bool:
        """The profile is a grid uploaded per instance (kinds "psd" and "profile")."""
        return self.kind in ("psd", "profile")


@dataclass(frozen=True)
class Void:
    """A sleeper that lost (part of) its ballast support.

    sleeper
        Index relative to the reference sleeper (sleeper 0 at x = 0).
    loss
        Support-loss factor in [0, 1]: the support stiffness and damping are scaled by
        ``1 - loss`` (1 = fully hanging, k2 = c2 = 0 under this sleeper).
    gap
        Gap [m] >= 0 between sleeper and ballast: the (tensionless) support engages only
        once the sleeper has moved down by ``gap`` relative to its ballast.
    """

    sleeper: int
    loss: float = 1.0
    gap: float = 0.0


@dataclass(frozen=True)
class Numerics:
    """Discretisation and run length.

    The front wheel starts at ``x = start - run_in``, drives ``run_in`` (not recorded, the
    start transient dies out) and then ``passage`` (recorded). With ``run_in_coarse > 0``
    the run-in's first ``run_in_coarse`` seconds take steps of ``run_in_factor`` dt: a
    time, the same at every speed, so that the instances of a batch change step together;
    the rest of the run-in and the passage take steps of ``dt``. The truncated rail spans
    ``length_ahead`` in front of the front wheel and ``length_behind`` behind the last one,
    and beyond each of its ends an absorbing layer of ``absorbing_length`` whose damping rate
    rises to ``absorbing_rate`` at the clamped ends (``tmem.rail``).
    """

    dt: float = 2.0e-5  # [s]
    element_length: float = 0.25  # [m]
    length_ahead: float = 15.0  # [m]
    length_behind: float = 15.0  # [m]
    run_in: float = 15.0  # [m]
    run_in_coarse: float = 0.0  # [s] of the run-in at steps of run_in_factor dt; 0: none
    run_in_factor: int = 1  # the coarse part's step, in steps of dt (1: no coarse part)
    start: float = -5.0  # [m], front-wheel x where recording begins
    passage: float = 30.0  # [m]
    record_every: int = 1  # record one step in this many
    newmark_gamma: float = 0.5
    newmark_beta: float = 0.25
    absorbing_length: float = 6.0  # [m], each absorbing layer, beyond length_ahead/behind
    absorbing_rate: float = 15000.0  # [1/s], the layers' damping rate at the clamped ends
    # the inertia of the pads' in-element deflection as they move through the elements
    # (tmem.rail, "Pads moving through the elements"); off only to measure what it does
    in_element_inertia: bool = True


@dataclass(frozen=True)
class Scenario:
    """One fully resolved instance: what ``tmem run`` simulates."""

    name: str
    speed: float  # [m/s]
    track: Track
    vehicle: Vehicle
    contact: Contact = field(default_factory=Contact)
    irregularity: Irregularity = field(default_factory=Irregularity)
    voids: tuple[Void, ...] = ()
    numerics: Numerics = field(default_factory=Numerics)

    # derived quantities of the run, one definition each
    @property
    def step_length(self) -> float:
        """[m] the train travels per time step: V dt."""
        return self.speed * self.numerics.dt

    @property
    def passage_steps(self) -> float:
        """Steps in the recorded passage, passage_m / (V dt) (not rounded)."""
        return self.numerics.passage / self.step_length

    @property
    def run_in_dt(self) -> float:
        """[s] the step of the run-in's coarse part: run_in_factor dt if it has one, else
        dt."""
        num = self.numerics
        return num.run_in_factor * num.dt if num.run_in_coarse > 0 else num.dt

    @property
    def coarse_steps(self) -> int:
        """Steps of run_in_dt that the run starts with (0: every step is dt)."""
        num = self.numerics
        if num.run_in_coarse <= 0 or num.run_in_factor <= 1:
            return 0
        return max(1, int(round(num.run_in_coarse / self.run_in_dt)))

    @property
    def coarse_run_in(self) -> bool:
        """The run starts with steps of another length than dt (a change of step after
        coarse_steps)."""
        return self.coarse_steps > 0

    @property
    def coarse_length(self) -> float:
        """[m] the front wheel drives in the run-in's coarse part."""
        return self.speed * (self.coarse_steps * self.run_in_dt)

    @property
    def first_recorded_step(self) -> int:
        """The step after which the passage starts (statistics and the first recorded row)."""
        num = self.numerics
        if not self.coarse_run_in:
            return max(1, int(round(num.run_in / self.step_length)))
        rest = num.run_in - self.coarse_length  # the run-in's part at dt
        return self.coarse_steps + max(1, int(round(rest / self.step_length)))

    @property
    def n_steps(self) -> int:
        """Steps of the whole run (run-in and passage)."""
        num = self.numerics
        if not self.coarse_run_in:
            return int(round((num.run_in + num.passage) / self.step_length))
        rest = num.run_in - self.coarse_length
        return self.coarse_steps + int(round((rest + num.passage) / self.step_length))
