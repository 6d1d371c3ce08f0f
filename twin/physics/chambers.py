"""The chambers as a MuJoCo engine plugin ("softtwin.chambers", ``_chambers.c``): the model
text, its parameters and a view of its state in ``mjData.plugin_state``.

The plugin library is ``gas_native``'s (built at first use, registering the plugin when loaded).
With it the twin is one ``mjModel``: ``mj_step``, ``mujoco.rollout`` and ``mujoco.batch`` advance
body, gas, valves, regulator and the sensor's latency ring without Python. Its inputs are the
actuators' ``ctrl`` (valve states 1/2/3 in valve mode, gauge setpoints [Pa] in pressure mode; the
mode is ``plugin_state[MODE]``); its outputs the plugin sensor ``chambers`` (``SENSOR_*``
slices). A reset leaves it idle (the actuators are plain motors, force = ctrl [Pa]); ``arm``
starts the gas at given pressures.
"""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np

from twin.physics.pneumatics import PENDING_CAPACITY, Gas
from twin.plant import N_CHAMBERS, Measurement, ValveState

PLUGIN = "softtwin.chambers"
NUMERIC = "softtwin_gas"
# plugin_state layout (see _chambers.c)
ACTIVE, MODE, K, FRESH, ERROR, ERRSTEP, WARN0, HEADER = range(8)
CH_P, CH_PPREV, CH_M, CH_VOL, CH_VOLPREV, CH_SP, CH_VALVE, CH_REQ, CH_NPEND, CH_PEND = range(10)
CH_STRIDE = CH_PEND + 2 * PENDING_CAPACITY
MODE_VALVES, MODE_PRESSURES = 1, 2
ERR_OVERFLOW, ERR_NONFINITE, ERR_CONFIG, ERR_WARNING = 1, 2, 10, 100
# numeric parameter layout
_NP_NAMES = (
    "p_atm p_sup c_in c_out b t0 n rho_atm rho_sup band delay dead length c_wall h latency"
    " quat_adr damping"
).split()
NP_AREA = len(_NP_NAMES)
_NP_H = _NP_NAMES.index("h")
NP_TEN0 = NP_AREA + N_CHAMBERS
NP_SIZE = NP_TEN0 + N_CHAMBERS
# the plugin sensor's outputs
SENSOR_DIM = 18
SENSOR_PRESSURE = slice(0, 6)  # gauge [Pa] at the current positions
SENSOR_VALVE = slice(6, 12)  # applied valve states
SENSOR_QUAT = slice(12, 16)  # the quaternion the link samples (latency steps old)
SENSOR_TILT = slice(16, 18)  # its tilt angle and direction [rad]

_MOTOR = re.compile(r'<motor name="(pressure\d)" tendon="(chamber\d)" gear="([^"]+)"[^/]*/>')


def nstate(ring: int) -> int:
    """Plugin state size [mjtNum] for a latency ring of ``ring`` quaternions."""
    return HEADER + N_CHAMBERS * CH_STRIDE + 4 * ring


_ACCEL = '    <accelerometer name="imu_accel" site="imu"/>\n'


def plugin_mjcf(xml: str, ring: int, accelerometer: bool = True) -> str:
    """``build_mjcf``'s text with the six pressure motors replaced by the plugin's actuators
    (same names, tendons and gears), its sensor and the parameter field added.
    ``accelerometer=False`` drops the accelerometer (~11 % of a step: its acceleration stage;
    nothing else depends on it) for studies that do not read it."""
    if not accelerometer:
        xml = xml.replace(_ACCEL, "", 1)
    if len(_MOTOR.findall(xml)) != N_CHAMBERS:
        raise ValueError("the model text has no six pressure motors to replace")
    xml = _MOTOR.sub(r'<plugin name="\1" instance="chambers" tendon="\2" gear="\3"/>', xml)
    # the arena: the default 5 segments use < 1 kB of MuJoCo's default 14 MB (a batch has one
    # per twin, zeroed when made): room for a few dense nv x nv matrices, at least 32 kB
    nv = xml.count('type="hinge"') + xml.count('type="slide"')
    ext = (
        f'  <size memory="{max(32, 6 * nv * nv * 8 // 1024 + 16)}K"/>\n'
        f'  <extension>\n    <plugin plugin="{PLUGIN}">\n      <instance name="chambers">'
        f'<config key="ring" value="{int(ring)}"/></instance>\n    </plugin>\n  </extension>\n'
        f'  <custom><numeric name="{NUMERIC}" size="{NP_SIZE}"/></custom>\n'
    )
    xml = xml.replace("  <worldbody>", ext + "  <worldbody>", 1)
    return xml.replace(
        "  </sensor>", '    <plugin name="chambers" instance="chambers"/>\n  </sensor>', 1
    )


def write_params(
    model: mujoco.MjModel,
    gas: Gas,
    dead_m3: float,
    length_m: float,
    areas_m2,
    ten0_m,
    dt_s: float,
    latency_steps: int,
    quat_adr: int,
    trapezoid_damping: bool,
) -> None:
    """The gas parameters (SI) into the model's numeric field (exact doubles, no text)."""
    vals = {
        "p_atm": gas.p_atm,
        "p_sup": gas.p_sup,
        "c_in": gas.c_in,
        "c_out": gas.c_out,
        "b": gas.b,
        "t0": gas.t0,
        "n": gas.n,
        "rho_atm": gas.rho_atm,
        "rho_sup": gas.rho_sup,
        "band": gas.band,
        "delay": gas.delay,
        "dead": dead_m3,
        "length": length_m,
        "c_wall": gas.c_wall,
        "h": dt_s,
        "latency": latency_steps,
        "quat_adr": quat_adr,
        "damping": 1.0 if trapezoid_damping else 0.0,
    }
    x = np.array([float(vals[k]) for k in _NP_NAMES] + list(areas_m2) + list(ten0_m))
    n = model.numeric(NUMERIC)
    n.data[:] = x


class PluginPneumatics:
    """The plugin's chamber state in ``data.plugin_state`` (the interface of ``Pneumatics``
    that the twin and its tests use)."""

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, gas: Gas, ten_ids: list[int]
    ) -> None:
        self.model, self.data, self.gas = model, data, gas
        self.p_atm, self.p_sup = gas.p_atm, gas.p_sup
        adr = int(model.plugin_stateadr[0])
        self._s = data.plugin_state[adr : adr + int(model.plugin_statenum[0])]
        self._ch = self._s[HEADER : HEADER + N_CHAMBERS * CH_STRIDE].reshape(N_CHAMBERS, -1)
        self._x = model.numeric(NUMERIC).data  # a live view: written by write_params
        self._ten_ids = list(ten_ids)
        self.mean_force = False

    # ---- state views --------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        return self._s

    @property
    def mass(self) -> np.ndarray:
        return self._ch[:, CH_M]

    @property
    def valve(self) -> np.ndarray:
        return self._ch[:, CH_VALVE].astype(np.int64)

    @property
    def _requested(self) -> np.ndarray:
        """The valve states last requested, a valve command in ctrl applied."""
        self._apply_now()
        return self._ch[:, CH_REQ].astype(np.int64)

    @property
    def volume(self) -> list[float]:
        """Chamber volumes [m^3] at the current positions."""
        return self.volumes_from_lengths(self.data.ten_length[self._ten_ids])

    @property
    def p_abs(self) -> np.ndarray:
        """Absolute pressures [Pa] at the current positions."""
        if not self._s[ACTIVE]:
            return np.full(N_CHAMBERS, self.p_atm)
        if self._s[FRESH]:
            return self._ch[:, CH_P].copy()
        vols = self.volume
        return np.array([self.gas.pressure(self.mass[i], vols[i]) for i in range(N_CHAMBERS)])

    def gauge(self) -> np.ndarray:
        return self.p_abs - self.p_atm

    @property
    def ten0(self) -> list[float]:
        return self._x[NP_TEN0:NP_SIZE].tolist()

    @property
    def t(self) -> float:
        return self._s[K] * self._x[_NP_H]

    @property
    def setpoint_abs(self) -> list[float | None]:
        if self._s[MODE] != MODE_PRESSURES:
            return [None] * N_CHAMBERS
        sup = self.p_sup - self.p_atm
        ctrl = self.data.ctrl[self._act_ids()]
        return [self.p_atm + min(max(float(c), 0.0), sup) for c in ctrl]

    def pending(self, i: int) -> list[tuple[float, int]]:
        self._apply_now()
        c = self._ch[i]
        n = int(c[CH_NPEND])
        cap = PENDING_CAPACITY
        return [(float(c[CH_PEND + j]), int(c[CH_PEND + cap + j])) for j in range(n)]

    def _act_ids(self) -> list[int]:
        m = self.model
        return [a for a in range(m.nu) if m.actuator_plugin[a] == 0]

    def volumes_from_lengths(self, lengths_m) -> list[float]:
        x = self._x.tolist()
        L, dead = x[_NP_NAMES.index("length")], x[_NP_NAMES.index("dead")]
        return [
            x[NP_AREA + i] * (L + float(lengths_m[i]) - x[NP_TEN0 + i]) + dead
            for i in range(N_CHAMBERS)
        ]

    # ---- commands -----------------------------------------------------------------------
    def arm(self, gauge_pa, lengths_m, valves) -> None:
        """Start the gas at ``gauge_pa`` [Pa] in the volumes of ``lengths_m`` [m], valves as
        given, nothing in flight, valve mode holding them (``Pneumatics.reset``)."""
        s = self._s
        s[:] = 0.0
        vols = self.volumes_from_lengths(lengths_m)
        for i in range(N_CHAMBERS):
            p = self.p_atm + float(gauge_pa[i])
            c = self._ch[i]
            c[CH_P] = c[CH_PPREV] = p
            c[CH_VOL] = c[CH_VOLPREV] = vols[i]
            c[CH_M] = self.gas.mass(p, vols[i])
            c[CH_VALVE] = c[CH_REQ] = int(valves[i])
            c[CH_SP] = math.nan
        s[ACTIVE], s[FRESH], s[MODE] = 1.0, 1.0, MODE_VALVES
        s[WARN0] = float(sum(int(w) for w in self.data.warning.number))
        if self._x[_NP_NAMES.index("damping")]:  # the explicit damping half of the first step
            d = self.data
            np.multiply(self.model.dof_damping, d.qvel, out=d.qfrc_applied)
            np.negative(d.qfrc_applied, out=d.qfrc_applied)
        self.data.ctrl[self._act_ids()] = [int(v) for v in valves]

    def command_valves(self, states, later_s: float = 0.0) -> None:
        """Valve states now; a switch lands ``later_s`` [s] + the valve delay from now
        (``Pneumatics.command_valves``)."""
        self._s[MODE] = MODE_VALVES
        self.data.ctrl[self._act_ids()] = [int(v) for v in states]
        self._apply_now(later_s)

    def command_pressures(self, setpoints_gauge_pa) -> None:
        self._s[MODE] = MODE_PRESSURES
        self.data.ctrl[self._act_ids()] = np.asarray(setpoints_gauge_pa, dtype=float)

    def _apply_now(self, later_s: float = 0.0) -> None:
        """A valve command outside a step (``close``): what the next step would queue, now
        (``later_s`` [s] later)."""
        s = self._s
        if not s[ACTIVE] or s[MODE] != MODE_VALVES:
            return
        delay = self.gas.delay + float(later_s)
        h = float(self._x[_NP_H])
        for i, a in enumerate(self._act_ids()):
            c, state = self._ch[i], int(self.data.ctrl[a])
            c[CH_SP] = math.nan
            n = int(c[CH_NPEND])
            if state != int(c[CH_REQ]) and n < PENDING_CAPACITY:
                c[CH_REQ] = state
                c[CH_PEND + n] = s[K] * h + delay
                c[CH_PEND + PENDING_CAPACITY + n] = state
                c[CH_NPEND] = n + 1


def measurement(
    sensordata: np.ndarray,
    adr: int,
    gyro_adr: int,
    accel_adr: int | None,
    k: int,
    nstep: int,
    latency_steps: int,
    period_s: float,
    dt_s: float,
    sample_tilt,
) -> Measurement:
    """The twin's measurement after control period ``k`` from one simulation's ``sensordata``
    (the plugin sensor at ``adr``), through the link's ``sample_tilt`` (noise, drops)."""
    s = sensordata
    o = s[adr : adr + SENSOR_DIM].copy()  # the measurement's arrays are views of this copy
    t_read = k * period_s
    taken = k * nstep - latency_steps
    if latency_steps == 0:
        t_taken = t_read
    elif taken <= 0:
        t_taken = 0.0  # the snapshot at reset
    else:
        kp, j = divmod(taken - 1, nstep)
        t_taken = kp * period_s + (j + 1) * dt_s
    angle, direction, fresh, age = sample_tilt(t_taken, t_read, float(o[16]), float(o[17]))
    return Measurement(
        t_s=t_read,
        angle_rad=angle,
        direction_rad=direction,
        pressure_pa=o[0:6],
        valve_state=o[6:12].astype(np.int8),
        fresh=fresh,
        sample_age_s=max(age, 0.0),
        extras={
            "quat_wxyz": o[12:16],
            "gyro_rad_s": s[gyro_adr : gyro_adr + 3].copy(),
            "accel_m_s2": accel(s, accel_adr),
        },
    )


def accel(sensordata: np.ndarray, adr: int | None) -> np.ndarray:
    """The accelerometer's 3 values [m/s^2] (a copy), NaN when the model has none."""
    return np.full(3, np.nan) if adr is None else sensordata[adr : adr + 3].copy()


EXHAUST = int(ValveState.EXHAUST)
