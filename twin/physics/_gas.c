/* Copyright 2026 the softtwin authors. Licensed under the Apache License, Version 2.0.
 *
 * Chamber gas, valve delay and pressure regulator of the twin, and the loop that runs a whole
 * control period: the queued command, then per physics step t_k -> t_k + h: the gas advances
 * one step (volume extrapolated), the actuator controls (force = gauge pressure * area) are the
 * gauge pressures AT t_k (the kick of MuJoCo's semi-implicit Euler at t_k; RK4, whose stages
 * hold ctrl over the step, gets the step's mean), mj_step2 integrates, and mj_step1 evaluates the
 * position and velocity stages (tendon lengths, sensors) at the NEW state t_k + h, so the chamber
 * volumes and the latency ring's sample of step k + 1 are those of t_k + h (after a plain
 * mj_step they would be one step old). mj_step1 + mj_step2 is mj_step split in two, bit for bit;
 * the first mj_step1 of a run is the mj_forward of the reset. The joint damping runs by the
 * trapezoidal rule (see TwinPlant): half of it implicit in the model, the other half applied
 * as qfrc_applied = -damp * qvel at the step's start velocity. At the end the period's outputs
 * (pressures, valves, the sensor sample of the latency ring, its tilt) so that Python makes one
 * call per period. The algorithm is twin/physics/pneumatics.py operation for operation (same
 * order of floating-point operations, no contraction), so both agree to rounding; read the
 * physics there. Built at first use by twin/physics/gas_native.py. */
#include <math.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define NCH 6
#define CAP 64
#define INFLATE 1
#define HOLD 2
#define EXHAUST 3

static const double RHO0 = 1.185, T_REF = 293.15, LAMINAR_RATIO = 0.999;
static const double PREDICTION_STEP_S = 0.0025;
static const double PI = 3.141592653589793; /* the double nearest pi, as Python's math.pi */

typedef struct {
  double p[NCH], p_prev[NCH], m[NCH], vol[NCH], vol_prev[NCH], sp[NCH]; /* sp NaN: valve mode */
  double pend_t[NCH][CAP];
  int pend_s[NCH][CAP];
  int npend[NCH], valve[NCH], requested[NCH];
  long long k;
} gas_state;

typedef struct {
  double p_atm, p_sup, c_in, c_out, b, t0, n, rho_atm, rho_sup, band, delay, h, dead, length;
  double c_wall;
  double area[NCH], ten0[NCH];
  int ten_id[NCH], act_id[NCH];
  int mean_force; /* 1: ctrl = the step's mean gauge pressure (RK4); 0: the pressure at t_k */
} gas_params;

enum { GAS_OK = 0, GAS_OVERFLOW = 1, GAS_NONFINITE = 2, GAS_WARNING = 100 };

static double iso_flow(double p_up, double p_down, double c, double b, double t_up) {
  if (p_up <= p_down) return 0.0;
  double r = p_down / p_up;
  double q_choked = c * RHO0 * p_up * sqrt(T_REF / t_up);
  if (r <= b) return q_choked;
  if (r <= LAMINAR_RATIO) {
    double x = (r - b) / (1.0 - b);
    return q_choked * sqrt(1.0 - x * x);
  }
  double x = (LAMINAR_RATIO - b) / (1.0 - b);
  return q_choked * sqrt(1.0 - x * x) * (1.0 - r) / (1.0 - LAMINAR_RATIO);
}

static double pressure(const gas_params* P, double m, double vol) {
  double p = P->p_atm * pow(m / (P->rho_atm * vol), P->n);
  double c = P->c_wall;
  if (c == 0.0) return p;
  double n = P->n, p_atm = P->p_atm, rho = P->rho_atm;
  for (int k = 0; k < 5; k++) {
    double v = vol + c * (p - p_atm);
    double f = log(p / p_atm) - n * log(m / (rho * v));
    p = p - f / (1.0 / p + n * c / v);
  }
  return p;
}

static double stiffening(const gas_params* P, double p, double vol) {
  double c = P->c_wall;
  return 1.0 / (1.0 + P->n * p * c / (vol + c * (p - P->p_atm)));
}

static double inflow(const gas_params* P, int state, double p) {
  double up, c;
  if (state == INFLATE) {
    up = P->p_sup;
    c = P->c_in;
  } else if (state == EXHAUST) {
    up = P->p_atm;
    c = P->c_out;
  } else {
    return 0.0;
  }
  if (p < up) return iso_flow(up, p, c, P->b, P->t0);
  if (p > up) {
    double t_ch = P->t0 * pow(p / P->p_atm, (P->n - 1.0) / P->n);
    return -iso_flow(p, up, c, P->b, t_ch);
  }
  return 0.0;
}

static double slope(const gas_params* P, int state, double p, double q) {
  double up, c;
  if (state == INFLATE) {
    up = P->p_sup;
    c = P->c_in;
  } else {
    up = P->p_atm;
    c = P->c_out;
  }
  if (p > up) {
    double dp = 1e-7 * p;
    return (inflow(P, state, p + dp) - q) / dp;
  }
  double b = P->b;
  double r = p / up;
  if (r <= b) return 0.0;
  double k = c * RHO0 * sqrt(T_REF / P->t0);
  if (r <= LAMINAR_RATIO) {
    double x = (r - b) / (1.0 - b);
    return -k * x / ((1.0 - b) * sqrt(1.0 - x * x));
  }
  double x = (LAMINAR_RATIO - b) / (1.0 - b);
  return -k * sqrt(1.0 - x * x) / (1.0 - LAMINAR_RATIO);
}

static double flow_step(const gas_params* P, int state, double m, double vol, double dt) {
  if (state == HOLD || dt <= 0.0) return m;
  double p = pressure(P, m, vol);
  double q = inflow(P, state, p);
  if (q == 0.0) return m;
  double m_lim = state == INFLATE ? P->rho_sup * (vol + P->c_wall * (P->p_sup - P->p_atm))
                                   : P->rho_atm * (vol + P->c_wall * 0.0);
  double jac = slope(P, state, p, q) * P->n * p / m * stiffening(P, p, vol);
  if (jac > 0.0) jac = 0.0;
  double m_new = m + dt * q / (1.0 - 0.5 * dt * jac);
  if ((q > 0.0 && m_new > m_lim) || (q < 0.0 && m_new < m_lim)) m_new = m_lim;
  return m_new;
}

static double rate(const gas_params* P, int state, double p, double m, double vol) {
  return P->n * p * inflow(P, state, p) / m * stiffening(P, p, vol);
}

static double predict(const gas_params* P, double m, double vol, int state, const double* pt,
                      const int* ps, int np, double ts, double t_end, double h) {
  double t_seg = ts;
  int s_seg = state;
  for (int j = 0; j <= np; j++) {
    double t_next = j < np ? pt[j] : t_end;
    int s_next = j < np ? ps[j] : 0;
    double t_flow = t_next - t_seg;
    if (t_flow > 1e-12 && s_seg != HOLD) {
      double c = ceil(t_flow / (h > PREDICTION_STEP_S ? h : PREDICTION_STEP_S) - 1e-9);
      int pieces = c > 1.0 ? (int)c : 1;
      double dtp = t_flow / pieces;
      for (int k = 0; k < pieces; k++) m = flow_step(P, s_seg, m, vol, dtp);
    }
    t_seg = t_next;
    s_seg = s_next;
  }
  return m;
}

static int push(gas_state* S, int i, double t_sw, int state) {
  if (S->npend[i] >= CAP) return GAS_OVERFLOW;
  S->pend_t[i][S->npend[i]] = t_sw;
  S->pend_s[i][S->npend[i]] = state;
  S->npend[i]++;
  return GAS_OK;
}

/* the regulator's request (see pneumatics.regulate); *want = 0 for none */
static int regulate(const gas_params* P, gas_state* S, int i, double sp, double p, double m,
                    double vol, int state, int requested, double ts, double h, int* want,
                    double* tau) {
  double band = P->band, delay = P->delay;
  int np = S->npend[i];
  *want = 0;
  *tau = 0.0;
  if (requested == HOLD && (state == HOLD || np)) {
    if (np || (sp - band <= p && p <= sp + band)) return GAS_OK;
    int w = p < sp ? INFLATE : EXHAUST;
    double edge = w == INFLATE ? sp - band : sp + band;
    double p_prev = S->p_prev[i];
    double back = (p_prev - edge) * (p - edge) < 0.0 ? h * (p - edge) / (p - p_prev) : 0.0;
    double r = rate(P, w, p, m, vol);
    if (r != 0.0 && (sp - p) / r < h) {
      if (push(S, i, ts + delay - back, w)) return GAS_OVERFLOW;
      *want = HOLD;
      *tau = (sp - p) / r - back;
      return GAS_OK;
    }
    *want = w;
    *tau = -back;
    return GAS_OK;
  }
  double m_pred = predict(P, m, vol, state, S->pend_t[i], S->pend_s[i], np, ts, ts + delay, h);
  double p_pred = pressure(P, m_pred, vol);
  double r = rate(P, requested, p_pred, m_pred, vol);
  if (requested == INFLATE) {
    if (p_pred + r * h < sp) return GAS_OK;
    if (p_pred > sp + band) {
      *want = EXHAUST;
      return GAS_OK;
    }
    *want = HOLD;
    *tau = p_pred < sp ? (sp - p_pred) / r : 0.0;
    return GAS_OK;
  }
  if (requested == EXHAUST) {
    if (p_pred + r * h > sp) return GAS_OK;
    if (p_pred < sp - band) {
      *want = INFLATE;
      return GAS_OK;
    }
    *want = HOLD;
    *tau = p_pred > sp ? (sp - p_pred) / r : 0.0;
    return GAS_OK;
  }
  if (p_pred < sp - band)
    *want = INFLATE;
  else if (p_pred > sp + band)
    *want = EXHAUST;
  return GAS_OK;
}

/* the gas one physics step, the volume extrapolated linearly over it; ctrl: the gauge pressures
 * at the step's start, or with mean_force their mean over the step (see Pneumatics.gas_step) */
static int gas_step(const gas_params* P, gas_state* S, double* ctrl) {
  double h = P->h;
  double ts = (double)S->k * h;
  double te = ts + h;
  double vent_limit = P->p_atm + P->band;
  for (int i = 0; i < NCH; i++) {
    double sp = S->sp[i];
    double p = S->p[i], m = S->m[i], vol = S->vol[i];
    int state = S->valve[i];
    if (!isnan(sp)) {
      int requested = S->requested[i], want = 0;
      double tau = 0.0;
      if (sp <= vent_limit) {
        want = requested != EXHAUST ? EXHAUST : 0;
      } else if (requested == HOLD && state == HOLD && !S->npend[i] && sp - P->band <= p &&
                 p <= sp + P->band) {
        want = 0;
      } else if (regulate(P, S, i, sp, p, m, vol, state, requested, ts, h, &want, &tau)) {
        return GAS_OVERFLOW;
      }
      if (want) {
        S->requested[i] = want;
        if (push(S, i, ts + P->delay + tau, want)) return GAS_OVERFLOW;
      }
    }
    int old = state;
    double m_start = m;
    double f_new = 1.0;
    while (S->npend[i] && te >= S->pend_t[i][0] - 1e-12) {
      double t_sw = S->pend_t[i][0];
      state = S->pend_s[i][0];
      int np = --S->npend[i];
      memmove(S->pend_t[i], S->pend_t[i] + 1, np * sizeof(double));
      memmove(S->pend_s[i], S->pend_s[i] + 1, np * sizeof(int));
      double f = (te - t_sw) / h;
      f_new = f < 0.0 ? 0.0 : f;
      f_new = f_new > 1.0 ? 1.0 : f_new;
    }
    double dv = vol - S->vol_prev[i];
    double v_end = vol + dv;
    if (old != state) {
      m = flow_step(P, old, m, vol + 0.5 * (1.0 - f_new) * dv, (1.0 - f_new) * h);
      m = flow_step(P, state, m, vol + (1.0 - 0.5 * f_new) * dv, f_new * h);
    } else {
      m = flow_step(P, state, m, vol + 0.5 * dv, h);
    }
    S->m[i] = m;
    S->p_prev[i] = p;
    if (P->mean_force) {
      double nk = P->n * stiffening(P, p, vol);
      double v_gas = vol + P->c_wall * (p - P->p_atm);
      double p_end = p * (1.0 + nk * ((m - m_start) / m_start - (v_end - vol) / v_gas));
      ctrl[i] = 0.5 * (p + p_end) - P->p_atm;
    } else {
      ctrl[i] = p - P->p_atm;
    }
    S->valve[i] = state;
    if (!isfinite(ctrl[i])) return GAS_NONFINITE;
  }
  S->k++;
  return GAS_OK;
}

/* volumes and pressures at the body's tendon lengths after the step */
static void follow_volume(const gas_params* P, gas_state* S, const double* lengths) {
  for (int i = 0; i < NCH; i++) {
    double vol = P->area[i] * (P->length + lengths[i] - P->ten0[i]) + P->dead;
    S->vol_prev[i] = S->vol[i];
    S->vol[i] = vol;
    S->p[i] = pressure(P, S->m[i], vol);
  }
}


/* the period context: what one ctypes call needs, set up once by gas_native.py */
typedef struct {
  const mjModel* m;
  mjData* d;
  const gas_params* P;
  gas_state* S;
  double* ring; /* ring_len x 4 sensor quaternions, slot k % ring_len: the state at t = k h */
  const double* damp; /* nv: the explicit half of the joint damping (qfrc_applied), or NULL */
  int nstep, ring_len, latency, quat_adr, gyro_adr, accel_adr;
  int cmd_mode; /* a queued command: 0 none, 1 valve states, 2 gauge pressure setpoints */
  int done;     /* physics steps completed by the last gas_period */
  double cmd[NCH];
  /* after gas_period: gauge pressures [6], sampled quaternion [4], gyro [3], accel [3],
   * sampled tilt angle, its direction, the physics step the sample was taken after, time */
  double out[20];
  signed char valve_out[NCH];
} gas_ctx;

/* the queued command (see Pneumatics.command_valves / command_pressures) */
int gas_apply(gas_ctx* c) {
  const gas_params* P = c->P;
  gas_state* S = c->S;
  int mode = c->cmd_mode;
  c->cmd_mode = 0;
  if (mode == 1) {
    double t_sw = (double)S->k * P->h + P->delay;
    for (int i = 0; i < NCH; i++) {
      S->sp[i] = NAN;
      int state = (int)c->cmd[i];
      if (state != S->requested[i]) {
        if (S->npend[i] >= CAP) return GAS_OVERFLOW;
        S->requested[i] = state;
        push(S, i, t_sw, state);
      }
    }
  } else if (mode == 2) {
    double sup = P->p_sup - P->p_atm;
    for (int i = 0; i < NCH; i++) {
      double v = c->cmd[i];
      v = v < 0.0 ? 0.0 : v;
      v = v > sup ? sup : v;
      S->sp[i] = P->p_atm + v;
    }
  }
  return GAS_OK;
}

/* tilt of the plate normal (see sensor.tilt_from_quat) */
static void tilt(const double* q, double* angle, double* direction) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  double nx = 2.0 * (x * z + w * y);
  double ny = 2.0 * (y * z - w * x);
  double nz = 1.0 - 2.0 * (x * x + y * y);
  double a = atan2(hypot(nx, ny), nz);
  double dir = a > 0.0 ? atan2(ny, nx) : 0.0;
  if (dir >= PI) dir -= 2.0 * PI;
  *angle = a;
  *direction = dir;
}

/* one control period: the queued command, nstep physics steps with the gas between them,
 * then the outputs. The position and velocity stages of the current state must be computed on
 * entry (the reset's mj_forward, or the previous period's last mj_step1). Returns GAS_OK, an error, or GAS_WARNING + the index of the MuJoCo warning
 * whose counter rose (the step it rose in is c->done). */
int gas_period(gas_ctx* c) {
  const mjModel* m = c->m;
  mjData* d = c->d;
  const gas_params* P = c->P;
  gas_state* S = c->S;
  int warn0[mjNWARNING];
  double lengths[NCH], ctrl[NCH];
  int rk4 = m->opt.integrator == mjINT_RK4; /* mj_step2 would integrate RK4 with Euler */
  c->done = 0;
  if (c->cmd_mode && gas_apply(c)) return GAS_OVERFLOW;
  for (int w = 0; w < mjNWARNING; w++) warn0[w] = d->warning[w].number;
  for (int j = 0; j < c->nstep; j++) {
    c->done = j;
    int err = gas_step(P, S, ctrl);
    if (err) return err;
    for (int i = 0; i < NCH; i++) d->ctrl[P->act_id[i]] = ctrl[i];
    if (c->damp)
      for (int v = 0; v < m->nv; v++) d->qfrc_applied[v] = -c->damp[v] * d->qvel[v];
    if (rk4)
      mj_step(m, d);
    else
      mj_step2(m, d);
    mj_step1(m, d); /* positions, velocities, their sensors at the new state */
    for (int w = 0; w < mjNWARNING; w++)
      if (d->warning[w].number != warn0[w]) return GAS_WARNING + w;
    for (int v = 0; v < m->nv; v++)
      if (!isfinite(d->qvel[v])) return GAS_NONFINITE;
    for (int i = 0; i < NCH; i++) lengths[i] = d->ten_length[P->ten_id[i]];
    follow_volume(P, S, lengths);
    memcpy(c->ring + 4 * (S->k % c->ring_len), d->sensordata + c->quat_adr, 4 * sizeof(double));
  }
  c->done = c->nstep;
  double* o = c->out;
  for (int i = 0; i < NCH; i++) {
    o[i] = S->p[i] - P->p_atm;
    c->valve_out[i] = (signed char)S->valve[i];
  }
  long long taken = S->k - c->latency;
  if (taken < 0) taken = 0;
  memcpy(o + 6, c->ring + 4 * (taken % c->ring_len), 4 * sizeof(double));
  /* gyro at the period's end; the accelerometer from the last step's acceleration stage, i.e.
   * at t_end - h (the new state's acceleration needs a whole mj_forward) */
  memcpy(o + 10, d->sensordata + c->gyro_adr, 3 * sizeof(double));
  memcpy(o + 13, d->sensordata + c->accel_adr, 3 * sizeof(double));
  tilt(o + 6, o + 16, o + 17);
  o[18] = (double)taken;
  o[19] = d->time;
  return GAS_OK;
}

/* the gas alone for nstep steps at fixed tendon lengths (tests of the gas model) */
int gas_steps(gas_ctx* c, const double* lengths, int nstep) {
  const gas_params* P = c->P;
  gas_state* S = c->S;
  double ctrl[NCH];
  if (c->cmd_mode && gas_apply(c)) return GAS_OVERFLOW;
  for (int j = 0; j < nstep; j++) {
    int err = gas_step(P, S, ctrl);
    if (err) return err;
    follow_volume(P, S, lengths);
  }
  return GAS_OK;
}
