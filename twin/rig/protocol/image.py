"""The controller on the board (protocol v2): the parameter image a controller is packed into.

``controller_image(ctrl)`` packs a Python controller (``SmcController`` of the paper or the
robust variant, ``PidController``, the feedback of ``TrackingSmc``: ``st_track_params``, 36 B)
into the byte image the board takes with CTRL_PARAMS: the C
structs ``st_smc_params`` (140 B) / ``st_pid_params`` (36 B) of
``firmware/softtwin_rig/controller.h``, little-endian float32 fields first, then u8 fields
(docs/rig-protocol.md sec. 8). The image's ``variant`` byte selects the robust variant's steps
(two-sample d_hat mean, its low-pass, adaptive switching gain, command deadband), its
``options`` byte the reference model (with ``tracking_pole``) and the switching average. A
board without ``codec.CAP_SMC_OPTIONS`` (firmware 0.1) takes only the first 132 bytes, which
carry every SMC without those options (``legacy=True``).
"""

from __future__ import annotations

import struct

from controllers.base import U_UNITS, Y_UNITS, command_limits
from controllers.pid import PidController
from controllers.smc import SmcController
from controllers.smc_tracking import TrackingSmc
from twin.rig import RigError
from twin.rig.protocol.codec import KIND_PID, KIND_SMC, KIND_TRACK

MAX_ORDER = 8
MAX_DELAY = 5
SMC_SIZE, SMC_SIZE_LEGACY, PID_SIZE, TRACK_SIZE = 140, 132, 36, 36
SMC_PAPER, SMC_ROBUST = 0, 1  # st_smc_params.variant
OPT_REFERENCE_MODEL, OPT_SWITCHING_AVERAGE = 0x01, 0x02  # st_smc_params.options
IMAGE_CHUNK = 56  # image bytes per CTRL_PARAMS frame


def not_on_board_reason(ctrl: object, legacy: bool = False) -> str | None:
    """Why ``ctrl`` cannot run on the board (one phrase), or None when it can; ``legacy``: a
    board of firmware 0.1 (no ``codec.CAP_SMC_OPTIONS``)."""
    if isinstance(ctrl, (PidController, TrackingSmc)):
        return None
    if not isinstance(ctrl, SmcController):
        return f"controller {type(ctrl).__name__} has no on-board port (allowed: smc, pid)"
    p = ctrl.params
    if legacy and _options(ctrl):
        return (
            "SMC options reference_model / switching_average need a board announcing them in"
            " CAPS (firmware 0.2); use --smc paper or flash the current firmware"
        )
    if _robust(ctrl) and not p.dhat_nyquist_zero:
        return "SMC with gain decay, d_hat filter or deadband but no two-sample d_hat mean"
    m = ctrl.model
    if m.n > MAX_ORDER or m.m > MAX_ORDER or ctrl.input_delay > MAX_DELAY:
        return f"ARX orders {m.n}, {m.m} / delay {ctrl.input_delay}; allowed: <= 8, 8 / 5"
    return None


def _robust(c: SmcController) -> bool:
    """True when any step of the robust variant is active (else the paper's law exactly)."""
    p = c.params
    return bool(
        p.dhat_nyquist_zero or p.dhat_filter_s or p.gain_decay != 1.0 or p.command_deadband_pa
    )


def _options(c: SmcController) -> int:
    """The ``options`` byte of the image: reference model, switching average."""
    p = c.params
    return (OPT_REFERENCE_MODEL if p.reference_model else 0) | (
        OPT_SWITCHING_AVERAGE if p.switching_average else 0
    )


def smc_image(c: SmcController, legacy: bool = False) -> bytes:
    """The 140-byte ``st_smc_params`` image of an SmcController (model units, float32);
    ``legacy``: its first 132 bytes, for a board of firmware 0.1 (no options)."""
    m = c.model
    ys, us = Y_UNITS[m.y_unit], U_UNITS[m.u_unit]
    lo, hi = command_limits(float(c.params.p_max_pa), bool(c.params.allow_negative))
    imp = c.impedance
    a = [float(v) for v in m.A] + [0.0] * (MAX_ORDER - m.n)
    b = [float(v) for v in m.B] + [0.0] * (MAX_ORDER - m.m)
    head = [c.dt, lo, hi, c.params.theta_limit_rad, ys, us, m.y_offset, m.u_offset]
    head += [imp.c1, imp.c2, imp.c3, c.switching_gain * ys, c.boundary_width * ys]
    robust = _robust(c)
    extra = [c._lam, c._gdecay, c._db] if robust else [1.0, 1.0, 0.0]
    variant = SMC_ROBUST if robust else SMC_PAPER
    image = struct.pack("<32f4B", *head, *a, *b, *extra, m.n, m.m, c.input_delay, variant)
    if legacy:
        if _options(c):
            raise RigError(f"--on-board: {not_on_board_reason(c, legacy=True)}")
        return image
    return image + struct.pack("<f4B", c.params.tracking_pole, _options(c), 0, 0, 0)


def pid_image(c: PidController) -> bytes:
    """The 36-byte ``st_pid_params`` image of a PidController."""
    p = c.params
    lo, hi = command_limits(float(p.p_max_pa), bool(p.allow_negative))
    vals = [p.dt, lo, hi, p.theta_limit_rad, p.k1, p.k2, p.gain_pa_per_rad_s, p.epsilon_rad_s]
    return struct.pack("<8f4B", *vals, int(p.brake_only), int(p.anti_windup), 0, 0)


def track_image(c: TrackingSmc) -> bytes:
    """The 36-byte ``st_track_params`` image of a TrackingSmc's feedback (its feedforward and
    target are sent by the host in CTRL_REF, ``twin.rig.host.onboard``)."""
    p = c.params
    lo, hi = command_limits(float(p.p_max_pa), bool(p.allow_negative))
    k = c.switching_gain_pa  # K = k_d Phi, / kappa after a soft robot's hold (reset)
    vals = [c.dt, lo, hi, p.theta_limit_rad, p.surface_lambda_per_s, p.boundary_layer_rad_s, k,
            c.deadband_pa]  # fmt: skip
    return struct.pack("<8f4B", *vals, int(p.derivative_span), 0, 0, 0)


def controller_image(ctrl: object, legacy: bool = False) -> tuple[int, bytes]:
    """(kind, image) for CTRL_START / CTRL_PARAMS; raises :class:`RigError` when impossible.
    ``legacy``: for a board without ``codec.CAP_SMC_OPTIONS`` (the 132-byte SMC image)."""
    why = not_on_board_reason(ctrl, legacy)
    if why is not None:
        raise RigError(f"--on-board: {why}")
    if isinstance(ctrl, PidController):
        return KIND_PID, pid_image(ctrl)
    if isinstance(ctrl, TrackingSmc):
        return KIND_TRACK, track_image(ctrl)
    assert isinstance(ctrl, SmcController)
    return KIND_SMC, smc_image(ctrl, legacy)
