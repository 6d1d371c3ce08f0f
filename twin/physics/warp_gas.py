"""The chambers' gas, valves and regulator as Warp kernels (float64), for the GPU path.

The same algorithm as ``_gas.c`` / ``pneumatics.py`` (read the physics there), one thread per
(world, chamber), its state in arrays of shape (worlds, 6[, 64]). The chamber volume comes from
the body's joint positions through the fixed tendons' coefficients (the tendon length is linear
in qpos), so the kernel needs no MuJoCo stage: it runs before each ``mujoco_warp.step`` exactly
where the plugin's advance and force do in C. Needs ``warp-lang`` (the extra ``softtwin[gpu]``).
"""

from __future__ import annotations

import warp as wp

F = wp.float64
CAP = 64
INFLATE, HOLD, EXHAUST = 1, 2, 3
# parameter columns (per world)
P_ATM, P_SUP, C_IN, C_OUT, B, T0, N, RHO_ATM, RHO_SUP, BAND, DELAY, DEAD, LENGTH, CWALL, H = range(
    15
)
NPARAM = 15

RHO0 = wp.constant(F(1.185))
T_REF = wp.constant(F(293.15))
LAM = wp.constant(F(0.999))
PRED_STEP = wp.constant(F(0.0025))
NAN = wp.constant(F(float("nan")))


@wp.func
def iso_flow(p_up: F, p_down: F, c: F, b: F, t_up: F) -> F:
    if p_up <= p_down:
        return F(0.0)
    r = p_down / p_up
    q_choked = c * RHO0 * p_up * wp.sqrt(T_REF / t_up)
    if r <= b:
        return q_choked
    if r <= LAM:
        x = (r - b) / (F(1.0) - b)
        return q_choked * wp.sqrt(F(1.0) - x * x)
    x = (LAM - b) / (F(1.0) - b)
    return q_choked * wp.sqrt(F(1.0) - x * x) * (F(1.0) - r) / (F(1.0) - LAM)


@wp.func
def pressure(prm: wp.array2d(dtype=F), w: int, m: F, vol: F) -> F:
    p_atm = prm[w, P_ATM]
    n = prm[w, N]
    rho = prm[w, RHO_ATM]
    p = p_atm * wp.pow(m / (rho * vol), n)
    c = prm[w, CWALL]
    if c == F(0.0):
        return p
    for _k in range(5):
        v = vol + c * (p - p_atm)
        f = wp.log(p / p_atm) - n * wp.log(m / (rho * v))
        p = p - f / (F(1.0) / p + n * c / v)
    return p


@wp.func
def stiffening(prm: wp.array2d(dtype=F), w: int, p: F, vol: F) -> F:
    c = prm[w, CWALL]
    return F(1.0) / (F(1.0) + prm[w, N] * p * c / (vol + c * (p - prm[w, P_ATM])))


@wp.func
def inflow(prm: wp.array2d(dtype=F), w: int, state: int, p: F) -> F:
    up = prm[w, P_ATM]
    c = prm[w, C_OUT]
    if state == INFLATE:
        up = prm[w, P_SUP]
        c = prm[w, C_IN]
    elif state != EXHAUST:
        return F(0.0)
    if p < up:
        return iso_flow(up, p, c, prm[w, B], prm[w, T0])
    if p > up:
        n = prm[w, N]
        t_ch = prm[w, T0] * wp.pow(p / prm[w, P_ATM], (n - F(1.0)) / n)
        return -iso_flow(p, up, c, prm[w, B], t_ch)
    return F(0.0)


@wp.func
def slope(prm: wp.array2d(dtype=F), w: int, state: int, p: F, q: F) -> F:
    up = prm[w, P_ATM]
    c = prm[w, C_OUT]
    if state == INFLATE:
        up = prm[w, P_SUP]
        c = prm[w, C_IN]
    if p > up:
        dp = F(1e-7) * p
        return (inflow(prm, w, state, p + dp) - q) / dp
    b = prm[w, B]
    r = p / up
    if r <= b:
        return F(0.0)
    k = c * RHO0 * wp.sqrt(T_REF / prm[w, T0])
    if r <= LAM:
        x = (r - b) / (F(1.0) - b)
        return -k * x / ((F(1.0) - b) * wp.sqrt(F(1.0) - x * x))
    x = (LAM - b) / (F(1.0) - b)
    return -k * wp.sqrt(F(1.0) - x * x) / (F(1.0) - LAM)


@wp.func
def flow_step(prm: wp.array2d(dtype=F), w: int, state: int, m: F, vol: F, dt: F) -> F:
    if state == HOLD or dt <= F(0.0):
        return m
    p = pressure(prm, w, m, vol)
    q = inflow(prm, w, state, p)
    if q == F(0.0):
        return m
    cw = prm[w, CWALL]
    m_lim = prm[w, RHO_ATM] * (vol + cw * F(0.0))
    if state == INFLATE:
        m_lim = prm[w, RHO_SUP] * (vol + cw * (prm[w, P_SUP] - prm[w, P_ATM]))
    jac = slope(prm, w, state, p, q) * prm[w, N] * p / m * stiffening(prm, w, p, vol)
    if jac > F(0.0):
        jac = F(0.0)
    m_new = m + dt * q / (F(1.0) - F(0.5) * dt * jac)
    if (q > F(0.0) and m_new > m_lim) or (q < F(0.0) and m_new < m_lim):
        m_new = m_lim
    return m_new


@wp.func
def rate(prm: wp.array2d(dtype=F), w: int, state: int, p: F, m: F, vol: F) -> F:
    return prm[w, N] * p * inflow(prm, w, state, p) / m * stiffening(prm, w, p, vol)


@wp.func
def predict(
    prm: wp.array2d(dtype=F),
    w: int,
    i: int,
    m: F,
    vol: F,
    state: int,
    pend_t: wp.array3d(dtype=F),
    pend_s: wp.array3d(dtype=wp.int32),
    npend: int,
    ts: F,
    t_end: F,
    h: F,
) -> F:
    t_seg = ts
    s_seg = state
    step = wp.max(h, PRED_STEP)
    for j in range(npend + 1):
        t_next = t_end
        s_next = 0
        if j < npend:
            t_next = pend_t[w, i, j]
            s_next = int(pend_s[w, i, j])
        t_flow = t_next - t_seg
        if t_flow > F(1e-12) and s_seg != HOLD:
            c = wp.ceil(t_flow / step - F(1e-9))
            pieces = 1
            if c > F(1.0):
                pieces = int(c)
            dtp = t_flow / F(pieces)
            for _k in range(pieces):
                m = flow_step(prm, w, s_seg, m, vol, dtp)
        t_seg = t_next
        s_seg = s_next
    return m


@wp.kernel
def gas_step_kernel(
    prm: wp.array2d(dtype=F),
    area: wp.array2d(dtype=F),
    ten0: wp.array2d(dtype=F),
    coef: wp.array3d(dtype=F),
    qpos: wp.array2d(dtype=wp.float32),
    mode: wp.array(dtype=wp.int32),
    cmd: wp.array2d(dtype=F),
    st: wp.array3d(dtype=F),
    ist: wp.array3d(dtype=wp.int32),
    pend_t: wp.array3d(dtype=F),
    pend_s: wp.array3d(dtype=wp.int32),
    act: wp.array(dtype=wp.int32),
    ctrl: wp.array2d(dtype=wp.float32),
):
    """One physics step of chamber i of world w (``gas_step`` after ``follow_volume``).

    st[w, i, :] = p, p_prev, m, vol, vol_prev, sp (NaN: valve mode);
    ist[w, i, :] = valve, requested, npend, k, fresh, error."""
    w, i = wp.tid()
    h = prm[w, H]
    if ist[w, i, 5] != 0:
        return
    ten = F(0.0)
    for j in range(coef.shape[2]):
        ten = ten + coef[w, i, j] * F(qpos[w, j])
    vol_k = area[w, i] * (prm[w, LENGTH] + ten - ten0[w, i]) + prm[w, DEAD]
    if ist[w, i, 4] == 0:
        st[w, i, 4] = st[w, i, 3]
        st[w, i, 3] = vol_k
        st[w, i, 0] = pressure(prm, w, st[w, i, 2], vol_k)
    ist[w, i, 4] = 0
    k = ist[w, i, 3]
    # the command (gas_apply: idempotent, every step)
    band = prm[w, BAND]
    delay = prm[w, DELAY]
    p_atm = prm[w, P_ATM]
    if mode[w] == 1:
        st[w, i, 5] = NAN
        s_cmd = int(cmd[w, i])
        if s_cmd != ist[w, i, 1]:
            np0 = ist[w, i, 2]
            if np0 >= CAP:
                ist[w, i, 5] = 1
                return
            ist[w, i, 1] = s_cmd
            pend_t[w, i, np0] = F(k) * h + delay
            pend_s[w, i, np0] = s_cmd
            ist[w, i, 2] = np0 + 1
    elif mode[w] == 2:
        v = wp.clamp(cmd[w, i], F(0.0), prm[w, P_SUP] - p_atm)
        st[w, i, 5] = p_atm + v
    ts = F(k) * h
    te = ts + h
    sp = st[w, i, 5]
    p = st[w, i, 0]
    m = st[w, i, 2]
    vol = st[w, i, 3]
    state = ist[w, i, 0]
    np_ = ist[w, i, 2]
    if not wp.isnan(sp):
        requested = ist[w, i, 1]
        want = 0
        tau = F(0.0)
        if sp <= p_atm + band:
            if requested != EXHAUST:
                want = EXHAUST
        elif requested == HOLD and state == HOLD and np_ == 0 and sp - band <= p and p <= sp + band:
            want = 0
        elif requested == HOLD and (state == HOLD or np_ > 0):
            if np_ == 0 and not (sp - band <= p and p <= sp + band):
                wnt = EXHAUST
                edge = sp + band
                if p < sp:
                    wnt = INFLATE
                    edge = sp - band
                p_prev = st[w, i, 1]
                back = F(0.0)
                if (p_prev - edge) * (p - edge) < F(0.0):
                    back = h * (p - edge) / (p - p_prev)
                r = rate(prm, w, wnt, p, m, vol)
                if r != F(0.0) and (sp - p) / r < h:
                    if np_ >= CAP:
                        ist[w, i, 5] = 1
                        return
                    pend_t[w, i, np_] = ts + delay - back
                    pend_s[w, i, np_] = wnt
                    np_ = np_ + 1
                    want = HOLD
                    tau = (sp - p) / r - back
                else:
                    want = wnt
                    tau = -back
        else:
            m_pred = predict(prm, w, i, m, vol, state, pend_t, pend_s, np_, ts, ts + delay, h)
            p_pred = pressure(prm, w, m_pred, vol)
            r = rate(prm, w, requested, p_pred, m_pred, vol)
            if requested == INFLATE:
                if not (p_pred + r * h < sp):
                    if p_pred > sp + band:
                        want = EXHAUST
                    else:
                        want = HOLD
                        if p_pred < sp:
                            tau = (sp - p_pred) / r
            elif requested == EXHAUST:
                if not (p_pred + r * h > sp):
                    if p_pred < sp - band:
                        want = INFLATE
                    else:
                        want = HOLD
                        if p_pred > sp:
                            tau = (sp - p_pred) / r
            else:
                if p_pred < sp - band:
                    want = INFLATE
                elif p_pred > sp + band:
                    want = EXHAUST
        if want != 0:
            if np_ >= CAP:
                ist[w, i, 5] = 1
                return
            ist[w, i, 1] = want
            pend_t[w, i, np_] = ts + delay + tau
            pend_s[w, i, np_] = want
            np_ = np_ + 1
    old = state
    f_new = F(1.0)
    while np_ > 0 and te >= pend_t[w, i, 0] - F(1e-12):
        t_sw = pend_t[w, i, 0]
        state = int(pend_s[w, i, 0])
        for j in range(np_ - 1):
            pend_t[w, i, j] = pend_t[w, i, j + 1]
            pend_s[w, i, j] = pend_s[w, i, j + 1]
        np_ = np_ - 1
        f_new = wp.clamp((te - t_sw) / h, F(0.0), F(1.0))
    dv = vol - st[w, i, 4]
    if old != state:
        m = flow_step(prm, w, old, m, vol + F(0.5) * (F(1.0) - f_new) * dv, (F(1.0) - f_new) * h)
        m = flow_step(prm, w, state, m, vol + (F(1.0) - F(0.5) * f_new) * dv, f_new * h)
    else:
        m = flow_step(prm, w, state, m, vol + F(0.5) * dv, h)
    st[w, i, 2] = m
    st[w, i, 1] = p
    ist[w, i, 0] = state
    ist[w, i, 2] = np_
    ist[w, i, 3] = k + 1
    g = p - p_atm
    if not wp.isfinite(g):
        ist[w, i, 5] = 2
    ctrl[w, act[i]] = wp.float32(g)


@wp.kernel
def damping_kernel(
    damp: wp.array2d(dtype=wp.float32),
    qvel: wp.array2d(dtype=wp.float32),
    qfrc: wp.array2d(dtype=wp.float32),
):
    """The explicit half of the trapezoidal joint damping at the step's start velocity."""
    w, v = wp.tid()
    qfrc[w, v] = -damp[w, v] * qvel[w, v]


@wp.kernel
def observe_kernel(
    prm: wp.array2d(dtype=F),
    area: wp.array2d(dtype=F),
    ten0: wp.array2d(dtype=F),
    coef: wp.array3d(dtype=F),
    qpos: wp.array2d(dtype=wp.float32),
    st: wp.array3d(dtype=F),
    ist: wp.array3d(dtype=wp.int32),
    out: wp.array2d(dtype=F),
):
    """Gauge pressure [Pa] of every chamber at the current joint positions."""
    w, i = wp.tid()
    if ist[w, i, 4] != 0:
        out[w, i] = st[w, i, 0] - prm[w, P_ATM]
        return
    ten = F(0.0)
    for j in range(coef.shape[2]):
        ten = ten + coef[w, i, j] * F(qpos[w, j])
    vol = area[w, i] * (prm[w, LENGTH] + ten - ten0[w, i]) + prm[w, DEAD]
    out[w, i] = pressure(prm, w, st[w, i, 2], vol) - prm[w, P_ATM]
