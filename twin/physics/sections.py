"""The sections of the twin's config: body, pneumatics, sensor, simulation, experiment.

Every field a user may change, in SI, with its unit, range and source (``twin.physics.fields``).
``twin.physics.config`` combines them into ``TwinConfig`` with the checks across sections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twin.physics.fields import ConfigError, quantity, validate_fields

ECOFLEX = "Smooth-On Ecoflex 00-30 technical bulletin"
ASSUMED = "assumption: the paper gives no dimensions"
_GEOMETRY_KEYS = tuple(
    "body." + k
    for k in (
        "outer_diameter_m",
        "chamber_diameter_m",
        "chamber_radius_m",
        "chamber_area_deviation",
        "chamber_radius_deviation",
    )
)


@dataclass(frozen=True)
class BodyConfig:
    """Geometry, material and damping of the silicone body and its top plate."""

    length_m: float = quantity(
        0.100,
        "m",
        "free length of the body above the clamp",
        gt=0,
        le=1.0,
        source=ASSUMED + " (<= 1 m: a desk-top soft robot; its own weight buckles it first)",
    )
    outer_diameter_m: float = quantity(
        0.035, "m", "outer diameter of the cylinder", gt=0, le=0.5, source=ASSUMED
    )
    chamber_diameter_m: float = quantity(
        0.008, "m", "diameter of each chamber", gt=0, le=0.5, source=ASSUMED
    )
    chamber_radius_m: float = quantity(
        0.011, "m", "radial position of the chamber centres", gt=0, le=0.5, source=ASSUMED
    )
    youngs_modulus_pa: float = quantity(
        69e3,
        "Pa",
        "Young's modulus of the silicone",
        gt=0,
        le=1e9,
        source=ECOFLEX + ": 100% modulus 10 psi (<= 1 GPa: stiffer is no soft robot; the body"
        " must also carry its own weight, checked as its buckling margin)",
    )
    poisson_ratio: float = quantity(
        0.49,
        "-",
        "Poisson's ratio (shear modulus G = E / (2 (1 + nu)))",
        ge=0,
        lt=0.5,
        source="nearly incompressible elastomer",
    )
    density_kg_m3: float = quantity(
        1070.0,
        "kg/m^3",
        "density of the silicone",
        gt=0,
        le=25e3,
        source=ECOFLEX + ": specific gravity 1.07",
    )
    plate_mass_kg: float = quantity(
        0.010,
        "kg",
        "mass of the top plate with the orientation sensor",
        ge=0,
        le=1.0,
        source="assumption: 3D-printed plate + IMU board",
    )
    plate_thickness_m: float = quantity(
        0.004,
        "m",
        "thickness of the top plate (at least 0.1 mm: a thinner disk's inertia is degenerate,"
        " A + B = C, which MuJoCo refuses once rounding tips it)",
        ge=1e-4,
        le=0.1,
        source=ASSUMED,
    )
    n_segments: int = quantity(
        5,
        "-",
        "number of rigid segments (= nodes with a pair of bending hinges)",
        ge=2,
        le=200,
        source="convergence study: f1 +0.7% of the Rayleigh beam at 5 segments, +0.2% at 10;"
        " held bend at 35 kPa +0.6% of the elastica at 5, +0.16% at 10",
    )
    damping_beta_s: float = quantity(
        0.022,
        "s",
        "stiffness-proportional (material) damping: joint damping = beta * EI / l",
        ge=0,
        le=1.0,
        source="calibrated to the paper's figure 1 (settling time)",
    )
    damping_quadratic: float = quantity(
        0.0,
        "-",
        "quadratic damping per joint as a fraction of beta*k*|omega| (1/(rad/s))",
        ge=0,
        le=10,
        source="calibrated (second damping term; 0 = not needed)",
    )
    shear: bool = quantity(
        False,
        "-",
        "add shear flexibility (Timoshenko) as slide joints per segment",
        source="option",
    )
    shear_coefficient: float = quantity(
        0.89,
        "-",
        "Timoshenko shear coefficient kappa of the section",
        gt=0,
        le=1,
        source="solid circle 6(1+nu)/(7+6nu)",
    )
    chamber_area_deviation: tuple[float, ...] = quantity(
        (0.0,) * 6,
        "-",
        "relative deviation of each chamber's area from nominal, chambers 0..5",
        ge=-0.5,
        le=0.5,
        source="manufacturing asymmetry; 0 = symmetric (a few % plausible for cast silicone)",
    )
    chamber_radius_deviation: tuple[float, ...] = quantity(
        (0.0,) * 6,
        "-",
        "relative deviation of each chamber's radial position from nominal, chambers 0..5",
        ge=-0.2,
        le=0.2,
        source="manufacturing asymmetry (core pin offset); 0 = symmetric",
    )
    wall_stiffness_deviation: tuple[float, ...] = quantity(
        (0.0,) * 6,
        "-",
        "relative deviation of the modulus of the 60-degree sector around each chamber",
        ge=-0.5,
        le=0.5,
        source="manufacturing asymmetry (uneven mixing or curing); 0 = symmetric",
    )

    def __post_init__(self) -> None:
        validate_fields("body", self)
        r_out = self.outer_diameter_m / 2
        wall = r_out - (self.chamber_radius_m + self.chamber_diameter_m / 2)
        if wall <= 0:
            raise ConfigError(
                f"body.chamber_radius_m = {self.chamber_radius_m:g} m leaves no outer wall with"
                f" chamber_diameter_m = {self.chamber_diameter_m:g} m; allowed: chamber_radius_m <"
                f" {r_out - self.chamber_diameter_m / 2:g} m",
                ("body.chamber_radius_m", "body.chamber_diameter_m", "body.outer_diameter_m"),
            )
        # adjacent chambers sit 60 deg apart: their centre distance equals the chamber radius
        if self.chamber_radius_m <= self.chamber_diameter_m:
            raise ConfigError(
                f"body.chamber_radius_m = {self.chamber_radius_m:g} m leaves no wall between"
                f" adjacent chambers of diameter {self.chamber_diameter_m:g} m; allowed:"
                f" chamber_radius_m > {self.chamber_diameter_m:g} m",
                ("body.chamber_radius_m", "body.chamber_diameter_m"),
            )
        for i in range(6):
            d_i = self.chamber_diameter_m * math.sqrt(1.0 + self.chamber_area_deviation[i])
            r_i = self.chamber_radius_m * (1.0 + self.chamber_radius_deviation[i])
            # each hole must stay inside the body and inside its own 60-degree sector
            if r_i + d_i / 2 >= r_out or d_i >= r_i:
                raise ConfigError(
                    f"body.chamber_radius_deviation[{i}] = {self.chamber_radius_deviation[i]:g}"
                    f" with chamber_area_deviation[{i}] = {self.chamber_area_deviation[i]:g}"
                    f" puts chamber {i} (radius {r_i:g} m, diameter {d_i:g} m) through a wall;"
                    f" allowed: radius + diameter/2 < {r_out:g} m and diameter < radius",
                    _GEOMETRY_KEYS,
                )

    @property
    def symmetric(self) -> bool:
        """No manufacturing deviation: the nominal six-fold symmetric section."""
        devs = (
            self.chamber_area_deviation
            + self.chamber_radius_deviation
            + self.wall_stiffness_deviation
        )
        return not any(devs)

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))


@dataclass(frozen=True)
class PneumaticsConfig:
    """Pump, 3/3 valves and chamber gas (ISO 6358 orifice flow)."""

    supply_pressure_pa: float = quantity(
        40e3,
        "Pa",
        "pump supply gauge pressure",
        gt=0,
        le=300e3,
        source="assumption: 12 V mini diaphragm pump near its stall pressure (<= 300 kPa: the"
        " rig protocol carries pressures as int16 in 10 Pa, at most 327.67 kPa)",
    )
    atmosphere_pa: float = quantity(
        101325.0,
        "Pa",
        "absolute atmospheric pressure",
        ge=30e3,
        le=120e3,
        source="standard atmosphere (30-120 kPa: from 9000 m altitude to below sea level)",
    )
    inflate_conductance_m3_s_pa: float = quantity(
        4e-9,
        "m^3/(s Pa)",
        "ISO 6358 sonic conductance C of the inflate path (buffer tank, tube and valve)",
        gt=0,
        le=1e-6,
        source="assumption: valve-limited path fed from a buffer tank the pump keeps charged,"
        " C = 0.4 dm^3/(s bar); a 0.5 L tank sags < 1 kPa per 35 kPa fill of a 10 mL chamber",
    )
    exhaust_conductance_m3_s_pa: float = quantity(
        3e-9,
        "m^3/(s Pa)",
        "ISO 6358 sonic conductance C of the exhaust path",
        gt=0,
        le=1e-6,
        source="assumption: miniature solenoid valve, C = 0.3 dm^3/(s bar)",
    )
    critical_pressure_ratio: float = quantity(
        0.3, "-", "ISO 6358 critical pressure ratio b", gt=0, lt=1, source="typical small valve"
    )
    dead_volume_m3: float = quantity(
        5e-6,
        "m^3",
        "tubing and fitting volume per chamber",
        ge=0,
        le=1e-3,
        source="assumption: 0.4 m of 4 mm tube",
    )
    polytropic_index: float = quantity(
        1.2,
        "-",
        "polytropic index n of the chamber gas",
        ge=1,
        le=1.4,
        source="between isothermal (1) and adiabatic (1.4)",
    )
    gas_temperature_k: float = quantity(
        293.15,
        "K",
        "supply gas temperature",
        ge=200,
        le=400,
        source="ISO 6358 reference 20 degC",
    )
    valve_delay_s: float = quantity(
        0.005,
        "s",
        "valve switching delay (dead time from command to flow)",
        ge=0,
        le=1.0,
        source="assumption: small solenoid valve (catalogue response times 5-10 ms); also the"
        " SMC's margin: with 2 ms the command's effect within its own period destabilises it",
    )
    wall_compliance_m3_pa: float = quantity(
        0.0,
        "m^3/Pa",
        "chamber wall compliance dV/dp: gas volume grows by this times the gauge pressure",
        ge=0,
        le=1e-8,
        source="assumption: 0 (the surrounding silicone carries the chamber; its deformation is"
        " the tendon elongation). A free thin-walled elastic tube (radius r, wall t, modulus E)"
        " would give dV/dp = 2 r V / (E t) from the hoop strain p r / (E t) (thin-walled"
        " pressure vessel, e.g. Timoshenko, Strength of Materials I, sec. 2.3)",
    )
    regulator_band_pa: float = quantity(
        500.0,
        "Pa",
        "half-width of the pressure regulator's hold band (a sealed valve reopens outside it)",
        ge=0,
        le=100e3,
        source="assumption: about 1 % of the supply (0.5 deg of bend at the actuation gain)",
    )
    actuation: str = quantity(
        "ideal",
        "-",
        "who realises pressure setpoints: ideal = the twin's own regulator (regulator_band_pa,"
        " exact switch instants); board = the rig board's regulator (firmware/softtwin_rig/"
        "regulator.cpp through its mirror twin/physics/board_regulator.py) every board_tick_s on"
        " its 10-bit ADC samples, the board_* model and band, and the orientation line's UART"
        " time added to the sensor latency",
        choices=("ideal", "board"),
        source="ideal: the twin as designed; board: what twin emulate --firmware runs",
    )
    # board actuation (actuation = "board"): the firmware's regulator and its model
    board_tick_s: float = quantity(
        5e-4, "s", "board: the regulator's period (the physics step made <= it)", gt=0, le=0.01,
        source="firmware: SOFTTWIN_REGULATOR_HZ = 2000 (Timer3)",
    )  # fmt: skip
    board_dead_time_s: float = quantity(
        0.005, "s", "board: the valve dead time its regulator assumes", ge=0, le=0.065,
        source="firmware: RegulatorConfig.dead_time_us (the nominal twin's, not the robot's)",
    )  # fmt: skip
    board_fill_time_s: float = quantity(
        0.005, "s", "board: its linearised inflation time constant", gt=0, le=10.0,
        source="firmware: RegulatorConfig.fill_time_us (fitted to the nominal twin's valve)",
    )  # fmt: skip
    board_vent_time_s: float = quantity(
        0.006, "s", "board: its linearised exhaust time constant", gt=0, le=10.0,
        source="firmware: RegulatorConfig.vent_time_us (fitted to the nominal twin's valve)",
    )  # fmt: skip
    board_supply_pa: float = quantity(
        40e3, "Pa", "board: the supply gauge pressure it assumes", gt=0, le=327e3,
        source="firmware: RegulatorConfig.supply_dapa",
    )  # fmt: skip
    board_band_pa: float = quantity(
        2000.0, "Pa", "board: its band half-width (reopen at once outside)", ge=0, le=327e3,
        source="firmware: Config.pressure_band_dapa (CAPS)",
    )  # fmt: skip
    board_trim_pa: float = quantity(
        250.0, "Pa", "board: a chamber quiet two dead times is trimmed beyond this", ge=0,
        le=327e3, source="firmware: RegulatorConfig.trim_dapa (two 10-bit sensor counts)",
    )  # fmt: skip
    board_sensor_line_s: float = quantity(
        0.0057, "s", "board: the orientation line's UART time, added to the sensor latency",
        ge=0, le=0.1, source="docs/rig-protocol.md sec. 4: 22 characters at 38400 baud",
    )  # fmt: skip
    board_command_delay_s: float = quantity(
        0.0, "s", "board: a host's pressure command's way to the board's regulator (its"
        " telemetry frame, the host's tick, the command frame); 0: the controller on the board",
        ge=0, le=0.1, source="twin rehearse, host rows: 115200-baud frames and --tick-phase",
    )  # fmt: skip
    board_hold_ramp_s: float = quantity(
        0.5, "s", "board: a held chamber is reached as the rig host does (setpoints ramped from"
        " exhaust over this, then held settle_s by the board's regulator); 0: held and at rest",
        ge=0, le=10.0, source="twin.rig.host.plant.RigPlant.reset (inflate_time_s = 0.5 s)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        validate_fields("pneumatics", self)


@dataclass(frozen=True)
class SensorConfig:
    """Orientation sensor on the top plate and its Bluetooth link (all off by default)."""

    noise_std_rad: float = quantity(
        0.0, "rad", "white noise on the bending angle", ge=0, le=0.5, source="off"
    )
    bias_rad: float = quantity(
        0.0, "rad", "constant bias on the bending angle", ge=-0.5, le=0.5, source="off"
    )
    latency_s: float = quantity(
        0.0,
        "s",
        "age of a sample when it is read (multiple of the physics step)",
        ge=0,
        le=1.0,
        source="off; HC-05 links add a few to 100+ ms",
    )
    drop_probability: float = quantity(
        0.0, "-", "probability that a sample is missing (held)", ge=0, lt=1, source="off"
    )
    seed: int = quantity(
        0, "-", "seed of the sensor noise and drop generator", ge=0, le=2**32 - 1, source="-"
    )

    def __post_init__(self) -> None:
        validate_fields("sensor", self)


@dataclass(frozen=True)
class SimConfig:
    """Time steps and the world."""

    physics_dt_s: float = quantity(
        0.001,
        "s",
        "MuJoCo time step",
        ge=1e-5,  # 100x finer than the default: the 5x-finer convergence checks fit well inside
        le=0.01,
        source="notes: stable and energy-consistent at 1 ms; refused above 0.8 of the stability"
        " limit of the fastest mode (2.6 ms at 5 segments, 1.06 ms at 10, 0.51 ms at 20)",
    )
    control_period_s: float = quantity(
        0.02,
        "s",
        "control period Ts (integer multiple of the physics step)",
        gt=0,
        le=1.0,
        source="paper: Ts = 0.02 s",
    )
    gravity: bool = quantity(True, "-", "gravity on (the body stands upright)", source="the rig")
    integrator: str = quantity(
        "implicitfast",
        "-",
        "MuJoCo integrator",
        choices=("implicitfast", "implicit", "RK4", "Euler"),
        source="-",
    )

    def __post_init__(self) -> None:
        validate_fields("sim", self)


@dataclass(frozen=True)
class ExperimentConfig:
    """The default deactuation experiment."""

    chamber: int = quantity(0, "-", "chamber held and then released", ge=0, le=5, source="-")
    actuation_pressure_pa: float = quantity(
        33e3,
        "Pa",
        "gauge pressure the chamber is held at before release",
        gt=0,
        source="calibrated to the paper's figure 1 (swing 50 deg; 35 kPa before the chamber"
        " moment acted at its true arm)",
    )
    # upper bounds: the heavily damped settling reaches rest in well under a second (the reset
    # then settles on until rest anyway); a minute is ample and keeps a run's cost bounded
    settle_s: float = quantity(
        1.0, "s", "settling time before release (heavily damped)", gt=0, le=60.0, source="-"
    )
    pre_release_s: float = quantity(
        0.1, "s", "samples logged before the release", ge=0, le=60.0, source="-"
    )
    duration_s: float = quantity(2.0, "s", "samples logged after the release", gt=0, source="-")

    def __post_init__(self) -> None:
        validate_fields("experiment", self)
