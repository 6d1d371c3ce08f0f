/* Copyright 2026 the softtwin authors. Licensed under the Apache License, Version 2.0.
 *
 * The chambers as a MuJoCo engine plugin, "softtwin.chambers": the gas, valve delays and
 * regulator of _gas.c (included below, the same functions) inside mj_step, so that the twin is
 * one mjModel that mj_step, mujoco.rollout and mujoco.batch advance without Python.
 *
 * One plugin instance serves the six chamber actuators and one sensor:
 * - actuator (the force at t_k): gauge pressure of the gas mass m_k in the volume of the tendon
 *   lengths at t_k, as the ctypes loop hands MuJoCo in ctrl; the gear is the chamber area;
 * - advance (after MuJoCo integrated t_k -> t_k + h; the tendon lengths are still those of
 *   t_k): the volumes follow the body, the command in ctrl is applied (valve mode: ctrl = valve
 *   states 1/2/3; pressure mode: ctrl = gauge setpoints [Pa]), the gas advances one step, the
 *   plate quaternion of t_k goes into the latency ring, and qfrc_applied becomes the explicit
 *   half of the trapezoidal joint damping for the coming step, -dof_damping * qvel at its start
 *   velocity (the model carries the implicit half), as the ctypes loop applies it: the plugin
 *   owns qfrc_applied (a passive-force capability would sum it in another order, which moves
 *   the trajectory by rounding, ~1e-11 rad over 2 s);
 * - sensor (position stage): gauge pressures, valve states, the quaternion the link samples
 *   (latency steps old), its tilt angle and direction.
 * Everything that changes in time is in plugin_state (layout below, twin/physics/chambers.py);
 * the parameters are the model's numeric field "softtwin_gas" (per model, so mujoco.batch may run
 * twins of different parameters). A reset leaves the instance idle: the actuators then act as
 * plain motors (force = ctrl [Pa]) and nothing else runs, which is how the twin settles. RK4 is
 * not served (its stages hold ctrl over the step at the step's mean pressure, which needs the
 * gas step before MuJoCo's integration; the twin runs RK4 through the ctypes loop). */
#include <stdlib.h>

#include <mujoco/mjplugin.h>

#include "_gas.c"

#define NUMERIC_NAME "softtwin_gas"
/* header of the instance state */
enum { ST_ACTIVE, ST_MODE, ST_K, ST_FRESH, ST_ERROR, ST_ERRSTEP, ST_WARN0, ST_HEADER };
/* per chamber block */
enum { CH_P, CH_PPREV, CH_M, CH_VOL, CH_VOLPREV, CH_SP, CH_VALVE, CH_REQ, CH_NPEND, CH_PEND };
#define CH_STRIDE (CH_PEND + 2 * CAP)
/* numeric parameters */
enum {
  NP_PATM, NP_PSUP, NP_CIN, NP_COUT, NP_B, NP_T0, NP_N, NP_RHOATM, NP_RHOSUP, NP_BAND,
  NP_DELAY, NP_DEAD, NP_LENGTH, NP_CWALL, NP_H, NP_LATENCY, NP_QUATADR, NP_DAMPING,
  NP_AREA, NP_TEN0 = NP_AREA + NCH, NP_SIZE = NP_TEN0 + NCH
};
#define NSENSOR 18
enum { ERR_CONFIG = 10 };

static int ring_len(const mjModel* m, int instance) {
  const char* s = mj_getPluginConfig(m, instance, "ring");
  int r = s && *s ? atoi(s) : 1;
  return r > 0 ? r : 1;
}

static int ch_nstate(const mjModel* m, int instance) {
  return ST_HEADER + NCH * CH_STRIDE + 4 * ring_len(m, instance);
}

static int ch_nsensordata(const mjModel* m, int instance, int sensor_id) { return NSENSOR; }

/* where things are in the model: structural, the same for every model of a batch (the
 * parameter VALUES are read from the model of each call, which may differ per simulation) */
typedef struct {
  int ok, numeric_adr, ring, sensor_adr;
  int act_id[NCH], ten_id[NCH];
  /* memo of the last pressure evaluation: the sensor, the force and the advance of one step
   * ask for the same (mass, volume) */
  double memo_m[NCH], memo_vol[NCH], memo_p[NCH];
} layout;

static int ch_init(const mjModel* m, mjData* d, int instance) {
  layout* L = (layout*)calloc(1, sizeof(layout));
  if (!L) return -1;
  int id = mj_name2id(m, mjOBJ_NUMERIC, NUMERIC_NAME);
  int n = 0;
  for (int a = 0; a < m->nactuator && n < NCH; a++) {
    if (m->actuator_plugin[a] != instance || m->actuator_trntype[a] != mjTRN_TENDON) continue;
    L->act_id[n] = a;
    L->ten_id[n] = m->actuator_trnid[2 * a];
    n++;
  }
  L->sensor_adr = -1;
  for (int j = 0; j < m->nsensor; j++)
    if (m->sensor_plugin[j] == instance) L->sensor_adr = m->sensor_adr[j];
  L->ring = ring_len(m, instance);
  L->ok = id >= 0 && m->numeric_size[id] >= NP_SIZE && n == NCH;
  L->numeric_adr = id >= 0 ? m->numeric_adr[id] : 0;
  d->plugin_data[instance] = (uintptr_t)L;
  return 0;
}

static void ch_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void ch_copy(mjData* dest, const mjModel* m, const mjData* src, int instance) {
  layout* L = (layout*)malloc(sizeof(layout));
  if (L) memcpy(L, (const void*)src->plugin_data[instance], sizeof(layout));
  dest->plugin_data[instance] = (uintptr_t)L;
}

static void ch_reset(const mjModel* m, mjtNum* state, void* data, int instance) {
  memset(state, 0, sizeof(mjtNum) * ch_nstate(m, instance));
}

/* the parameters from the numeric field of m and the actuators of this instance; 0 if the
 * model is malformed */
static int params(const mjModel* m, const layout* L, gas_params* P) {
  if (!L || !L->ok) return 0;
  const mjtNum* x = m->numeric_data + L->numeric_adr;
  P->p_atm = x[NP_PATM];
  P->p_sup = x[NP_PSUP];
  P->c_in = x[NP_CIN];
  P->c_out = x[NP_COUT];
  P->b = x[NP_B];
  P->t0 = x[NP_T0];
  P->n = x[NP_N];
  P->rho_atm = x[NP_RHOATM];
  P->rho_sup = x[NP_RHOSUP];
  P->band = x[NP_BAND];
  P->delay = x[NP_DELAY];
  P->dead = x[NP_DEAD];
  P->length = x[NP_LENGTH];
  P->c_wall = x[NP_CWALL];
  P->h = x[NP_H];
  P->mean_force = 0;
  for (int n = 0; n < NCH; n++) {
    P->act_id[n] = L->act_id[n]; /* its control: ctrl[actuator_ctrladr[a]] */
    P->ten_id[n] = L->ten_id[n];
    P->area[n] = x[NP_AREA + n];
    P->ten0[n] = x[NP_TEN0 + n];
  }
  return 1;
}

static double volume(const gas_params* P, const mjData* d, int i) {
  return P->area[i] * (P->length + d->ten_length[P->ten_id[i]] - P->ten0[i]) + P->dead;
}

/* pressure(P, m, vol), remembered for the next call with the same inputs */
static double pressure_memo(const gas_params* P, layout* L, int i, double m, double vol) {
  if (L->memo_m[i] == m && L->memo_vol[i] == vol) return L->memo_p[i];
  double p = pressure(P, m, vol);
  L->memo_m[i] = m;
  L->memo_vol[i] = vol;
  L->memo_p[i] = p;
  return p;
}

/* the gauge pressure [Pa] of chamber i at the current positions */
static double gauge_now(const gas_params* P, layout* L, const mjtNum* s, const mjData* d, int i) {
  const mjtNum* c = s + ST_HEADER + i * CH_STRIDE;
  double p = s[ST_FRESH] != 0.0 ? c[CH_P] : pressure_memo(P, L, i, c[CH_M], volume(P, d, i));
  return p - P->p_atm;
}

static double warnings(const mjData* d) {
  double n = 0.0;
  for (int w = 0; w < mjNWARNING; w++) n += d->warning[w].number;
  return n;
}

static void unpack(const mjtNum* s, gas_state* S) {
  for (int i = 0; i < NCH; i++) {
    const mjtNum* c = s + ST_HEADER + i * CH_STRIDE;
    S->p[i] = c[CH_P];
    S->p_prev[i] = c[CH_PPREV];
    S->m[i] = c[CH_M];
    S->vol[i] = c[CH_VOL];
    S->vol_prev[i] = c[CH_VOLPREV];
    S->sp[i] = c[CH_SP];
    S->valve[i] = (int)c[CH_VALVE];
    S->requested[i] = (int)c[CH_REQ];
    int np = (int)c[CH_NPEND];
    S->npend[i] = np;
    for (int j = 0; j < np; j++) {
      S->pend_t[i][j] = c[CH_PEND + j];
      S->pend_s[i][j] = (int)c[CH_PEND + CAP + j];
    }
  }
  S->k = (long long)s[ST_K];
}

static void pack(const gas_state* S, mjtNum* s) {
  for (int i = 0; i < NCH; i++) {
    mjtNum* c = s + ST_HEADER + i * CH_STRIDE;
    c[CH_P] = S->p[i];
    c[CH_PPREV] = S->p_prev[i];
    c[CH_M] = S->m[i];
    c[CH_VOL] = S->vol[i];
    c[CH_VOLPREV] = S->vol_prev[i];
    c[CH_SP] = S->sp[i];
    c[CH_VALVE] = S->valve[i];
    c[CH_REQ] = S->requested[i];
    int np = S->npend[i];
    c[CH_NPEND] = np;
    for (int j = 0; j < np; j++) {
      c[CH_PEND + j] = S->pend_t[i][j];
      c[CH_PEND + CAP + j] = S->pend_s[i][j];
    }
  }
  s[ST_K] = (mjtNum)S->k;
}

/* the command in ctrl (see gas_apply in _gas.c, applied every step: it is idempotent) */
static int apply_ctrl(const mjModel* m, const gas_params* P, gas_state* S, const mjData* d,
                      int mode) {
  if (mode == 1) {
    double t_sw = (double)S->k * P->h + P->delay;
    for (int i = 0; i < NCH; i++) {
      S->sp[i] = NAN;
      double v = d->ctrl[m->actuator_ctrladr[P->act_id[i]]];
      if (!(v == INFLATE || v == HOLD || v == EXHAUST)) return GAS_NONFINITE;
      int state = (int)v;
      if (state != S->requested[i]) {
        if (S->npend[i] >= CAP) return GAS_OVERFLOW;
        S->requested[i] = state;
        push(S, i, t_sw, state);
      }
    }
  } else if (mode == 2) {
    double sup = P->p_sup - P->p_atm;
    for (int i = 0; i < NCH; i++) {
      double v = d->ctrl[m->actuator_ctrladr[P->act_id[i]]];
      if (!isfinite(v)) return GAS_NONFINITE;
      v = v < 0.0 ? 0.0 : v;
      v = v > sup ? sup : v;
      S->sp[i] = P->p_atm + v;
    }
  }
  return GAS_OK;
}

static void ch_advance(const mjModel* m, mjData* d, int instance) {
  mjtNum* s = d->plugin_state + m->plugin_stateadr[instance];
  if (s[ST_ACTIVE] == 0.0 || s[ST_ERROR] != 0.0) return;
  layout* L = (layout*)d->plugin_data[instance];
  gas_params P;
  gas_state S;
  if (!params(m, L, &P) || m->opt.integrator == mjINT_RK4) {
    s[ST_ERROR] = ERR_CONFIG;
    return;
  }
  const mjtNum* x = m->numeric_data + L->numeric_adr;
  unpack(s, &S);
  long long k = S.k;
  if (s[ST_FRESH] == 0.0) { /* the volumes follow the body to t_k (follow_volume) */
    for (int i = 0; i < NCH; i++) {
      double vol = volume(&P, d, i);
      S.vol_prev[i] = S.vol[i];
      S.vol[i] = vol;
      S.p[i] = pressure_memo(&P, L, i, S.m[i], vol);
    }
  }
  double ctrl[NCH];
  /* a MuJoCo warning since arm (a divergence resets mjData, and so this state, to idle) */
  int err = warnings(d) != s[ST_WARN0] ? GAS_WARNING : GAS_OK;
  if (!err) err = apply_ctrl(m, &P, &S, d, (int)s[ST_MODE]);
  if (!err) err = gas_step(&P, &S, ctrl);
  if (err) {
    s[ST_ERROR] = err;
    s[ST_ERRSTEP] = (mjtNum)k;
    return;
  }
  pack(&S, s);
  s[ST_FRESH] = 0.0;
  int r = L->ring;
  mjtNum* ring = s + ST_HEADER + NCH * CH_STRIDE;
  memcpy(ring + 4 * (k % r), d->sensordata + (int)x[NP_QUATADR], 4 * sizeof(mjtNum));
  if (x[NP_DAMPING] != 0.0)
    for (int v = 0; v < m->nv; v++) d->qfrc_applied[v] = -m->dof_damping[v] * d->qvel[v];
}

static void ch_compute(const mjModel* m, mjData* d, int instance, int capability) {
  const mjtNum* s = d->plugin_state + m->plugin_stateadr[instance];
  int active = s[ST_ACTIVE] != 0.0;
  layout* L = (layout*)d->plugin_data[instance];
  gas_params P;
  int ok = params(m, L, &P);
  if (capability == mjPLUGIN_ACTUATOR) {
    for (int a = 0, i = 0; a < m->nactuator; a++) {
      if (m->actuator_plugin[a] != instance) continue;
      double f = d->ctrl[m->actuator_ctrladr[a]]; /* idle: a plain motor, force = ctrl [Pa] */
      if (active && ok && i < NCH) f = gauge_now(&P, L, s, d, i);
      d->actuator_force[m->actuator_outadr[a]] = f;
      i++;
    }
  } else if (capability == mjPLUGIN_SENSOR && L && L->sensor_adr >= 0) {
    {
      mjtNum* o = d->sensordata + L->sensor_adr;
      memset(o, 0, NSENSOR * sizeof(mjtNum));
      if (!active || !ok) return;
      const mjtNum* x = m->numeric_data + L->numeric_adr;
      for (int i = 0; i < NCH; i++) {
        o[i] = gauge_now(&P, L, s, d, i);
        o[NCH + i] = s[ST_HEADER + i * CH_STRIDE + CH_VALVE];
      }
      long long k = (long long)s[ST_K], lat = (long long)x[NP_LATENCY];
      const mjtNum* q = d->sensordata + (int)x[NP_QUATADR];
      if (lat > 0) {
        long long taken = k - lat < 0 ? 0 : k - lat;
        q = s + ST_HEADER + NCH * CH_STRIDE + 4 * (taken % L->ring);
      }
      memcpy(o + 12, q, 4 * sizeof(mjtNum));
      tilt(o + 12, o + 16, o + 17);
    }
  }
}

/* one control period of the twin as TwinPlant steps it: mj_step2 (its stages are those of the
 * last mj_step1, or of the reset's mj_forward), nstep - 1 mj_step, then mj_step1 (positions,
 * velocities and their sensors at the new state); one ctypes call instead of three */
void ch_period(const mjModel* m, mjData* d, int nstep) {
  mj_step2(m, d);
  for (int j = 1; j < nstep; j++) mj_step(m, d);
  mj_step1(m, d);
}

static const char* const ch_attributes[] = {"ring"};

mjPLUGIN_LIB_INIT(softtwin_chambers) {
  mjpPlugin p;
  mjp_defaultPlugin(&p);
  p.name = "softtwin.chambers";
  p.capabilityflags = mjPLUGIN_ACTUATOR | mjPLUGIN_SENSOR;
  p.needstage = mjSTAGE_POS;
  p.nattribute = 1;
  p.attributes = ch_attributes;
  p.nstate = ch_nstate;
  p.nsensordata = ch_nsensordata;
  p.init = ch_init;
  p.destroy = ch_destroy;
  p.copy = ch_copy;
  p.reset = ch_reset;
  p.compute = ch_compute;
  p.advance = ch_advance;
  mjp_registerPlugin(&p);
}
