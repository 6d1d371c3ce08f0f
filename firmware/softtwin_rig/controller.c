/* softtwin on-board controllers: SMC (controllers/smc.py) and PID with deadband
 * (controllers/pid.py) in float32. The PID mirrors the Python statement by statement.
 *
 * The SMC computes the same law, in the same steps (disturbance estimate from the applied
 * input, prediction over the input delay, sliding value, u_eq + u_sw, clipping, regressor
 * update), but centred on the newest output y(k): the command inverts the one-step gain B_0,
 * so an absolute rounding of eps |y| in the regressor sums becomes eps |y| / B_0 in the
 * command - for a plant whose full-range step moves y by a few percent per period that is
 * ~2e-5 of the command range in float32. Written with y(k-i) - y(k) (exact for nearby samples),
 * e(k) - e(k-1) and the stiffness k_bar = c1 + c2 + c3, each term is of the size of the motion
 * over a period; the history is kept in rad and differenced before the scaling to model units,
 * so y_offset (which cancels from the law) adds no rounding either.
 * The identities used (S1 = 1 - sum A):
 *   d_hat = y - sum A_i y(k-1-i) - sum B_j v(k-1-j) = dc + y S1,
 *           dc = -sum A_i (y(k-1-i) - y) - sum B_j v(k-1-j)
 *   sum A_i y(k-i) + sum B_j v + d_hat - y_ref(k+1) = q + E,  q = sum A_i (y(k-i) - y) + sum
 *           B_j v + dc,  E = y - y_ref(k+1)
 *   c1 e(k-2) + c2 e(k-1) + c3 e(k) = c1 (e(k-2) - e(k-1)) + k_bar e(k-1) + c3 (e(k) - e(k-1))
 * Sums run from index 0 upward.
 * The robust variant (params.variant = 1) adds the two-sample mean and the low-pass of d_hat,
 * the adaptive switching gain and the command deadband of controllers/smc.py, in that order.
 * The reference model (params.options, SmcParams.reference_model) replaces y_ref(k+1) by the
 * target y_ref(k+1) + r(k+1), r the eq. 7 free response from the release, run in differences
 * (r, r(k) - r(k-1)), and places the deviation from it on the double pole q:
 *   (q_sum + E_t) + k1 e_d1 + k2 e_d,  k1 = q^2, k2 = -2 q,  kq = 1 + k2 + k1 = (1 - q)^2,
 * with the r terms of the delayed form collected as differences of r plus kq r (controller.c
 * st_smc_step), so each is of the size of the motion over a period as above.
 * The tracking SMC's feedback (ST_KIND_TRACK) follows TrackingSmc.step statement by statement;
 * its feedforward and target come from the host (controller.h). */
#include "controller.h"

#include <string.h>

typedef char st_smc_size_check[sizeof(st_smc_params) == 140 ? 1 : -1];
typedef char st_pid_size_check[sizeof(st_pid_params) == 36 ? 1 : -1];
typedef char st_track_size_check[sizeof(st_track_params) == 36 ? 1 : -1];

unsigned st_smc_params_size(void) { return (unsigned)sizeof(st_smc_params); }
unsigned st_pid_params_size(void) { return (unsigned)sizeof(st_pid_params); }
unsigned st_smc_state_size(void) { return (unsigned)sizeof(st_smc); }
unsigned st_pid_state_size(void) { return (unsigned)sizeof(st_pid); }
unsigned st_track_params_size(void) { return (unsigned)sizeof(st_track_params); }
unsigned st_track_state_size(void) { return (unsigned)sizeof(st_track); }

static int st_finite(float x) { return x == x && x - x == 0.0f; }

static int all_finite(const float* x, unsigned n) {
  unsigned i;
  for (i = 0; i < n; ++i) {
    if (!st_finite(x[i])) return 0;
  }
  return 1;
}

static float clipf(float x, float lo, float hi) { return x < lo ? lo : x > hi ? hi : x; }

static int angle_ok(float x, float limit) { return -limit <= x && x <= limit; }

/* Shared header checks: dt > 0, u_lo <= u_hi, 0 < theta_limit <= pi. */
static int check_header(float dt, float lo, float hi, float limit) {
  if (!(dt > 0.0f) || !(lo <= hi) || !(limit > 0.0f && limit <= 3.14159274f)) return 1;
  return 0;
}

/* ---- SMC ----------------------------------------------------------------------------------- */
int st_smc_init(st_smc* c, const st_smc_params* p) {
  if (!all_finite(&p->dt, 32u) || !st_finite(p->tracking_pole)) return 1;
  if (check_header(p->dt, p->u_lo, p->u_hi, p->theta_limit)) return 2;
  if (!(p->y_scale > 0.0f) || !(p->u_scale > 0.0f)) return 3;
  if (p->n < 1 || p->n > ST_MAX_ORDER || p->m < 1 || p->m > ST_MAX_ORDER) return 4;
  if (p->input_delay > ST_MAX_DELAY || (p->input_delay > 1 && p->n < 2)) return 5;
  if (p->B[0] == 0.0f || !(p->c3 > 0.0f)) return 6;
  if (!(p->G >= 0.0f) || !(p->delta >= 0.0f)) return 7;
  if (p->variant > ST_SMC_ROBUST) return 9;
  if (p->variant == ST_SMC_ROBUST &&
      (!(p->dhat_weight > 0.0f && p->dhat_weight <= 1.0f) ||
       !(p->gain_decay >= 0.0f && p->gain_decay <= 1.0f) || !(p->deadband_pa >= 0.0f))) {
    return 10;
  }
  if ((p->options & ~(ST_SMC_REFERENCE_MODEL | ST_SMC_SWITCHING_AVERAGE)) || p->reserved[0] ||
      p->reserved[1] || p->reserved[2] ||
      !(p->tracking_pole >= 0.0f && p->tracking_pole < 1.0f)) {
    return 11;
  }
  memset(c, 0, sizeof(*c));
  c->p = *p;
  c->inv_b0 = 1.0f / p->B[0];
  c->inv_us = 1.0f / p->u_scale;
  c->inv_c3b0 = 1.0f / (p->c3 * p->B[0]);
  c->inv_delta = p->delta > 0.0f ? 1.0f / p->delta : 0.0f;
  c->g_c3b0 = p->G * c->inv_c3b0;
  c->k_bar = p->c1 + p->c2 + p->c3;
  {
    float sum_a = 0.0f;
    unsigned i;
    for (i = 0; i < p->n; ++i) sum_a += p->A[i];
    c->one_minus_sum_a = 1.0f - sum_a;
  }
  {
    const float q = p->tracking_pole, one_q = 1.0f - q;
    c->k1 = q * q;
    c->k2 = -2.0f * q;
    c->k2p1 = 1.0f + c->k2;
    c->kq = one_q * one_q; /* 1 + k2 + k1 without the cancellation */
    c->kc = c->k_bar / p->c3;
    c->ac = p->c1 / p->c3;
  }
  return 0;
}

void st_smc_reset(st_smc* c, float theta0_rad, float u0_pa, int has_ref, float theta_ref_rad) {
  const st_smc_params* p = &c->p;
  const float v0 = u0_pa * p->u_scale - p->u_offset;
  unsigned i;
  c->theta0 = theta0_rad;
  for (i = 0; i < (unsigned)p->n + 1u; ++i) c->th[i] = theta0_rad;
  for (i = 0; i < (unsigned)p->m + p->input_delay; ++i) c->vh[i] = v0;
  c->ref_pending = !has_ref;
  c->ref = has_ref ? theta_ref_rad : 0.0f;
  c->e1 = c->e2 = (theta0_rad - c->ref) * p->y_scale;
  c->first = 1;
  c->s = c->d_hat = c->v_sw = 0.0f;
  c->v_eq = v0;
  c->u_cmd = c->u = u0_pa;
  c->dc_prev = c->g = c->s_prev = 0.0f;
  c->gfac = 1.0f;
  c->have_d = 0;
  c->r = c->dr = c->rt = 0.0f;
  c->r_started = 0;
}

void st_smc_signals(const st_smc* c, float* out) {
  const st_smc_params* p = &c->p;
  out[0] = c->s;
  /* d_hat = dc + y S1 (controller.c header), formed here rather than in every step */
  out[1] = c->d_hat + (c->th[0] * p->y_scale - p->y_offset) * c->one_minus_sum_a;
  out[2] = c->v_eq;
  out[3] = c->v_sw;
  out[4] = c->u_cmd;
  out[5] = c->u;
}

/* sum_{i<len} a[i] * x[i], from i = 0 (0 for len = 0); the first term is not added to 0, which
 * gives the same value (0 + x = x) one float addition sooner */
static float dot(const float* a, const float* x, unsigned len) {
  float acc;
  unsigned i;
  if (len == 0) return 0.0f;
  acc = a[0] * x[0];
  for (i = 1; i < len; ++i) acc += a[i] * x[i];
  return acc;
}

/* Adaptive switching gain (robust variant): the factor on G at s(k-1) = s; each sign change of
 * s against s(k-2) (a crossing of the surface) multiplies it by gain_decay. */
static float gain_factor(st_smc* c, float s) {
  const float sp = c->s_prev;
  if ((s < 0.0f && sp > 0.0f) || (s > 0.0f && sp < 0.0f)) c->gfac *= c->p.gain_decay;
  return c->gfac;
}

/* Command deadband (robust variant): |u| below deadband_pa vents both chambers (u = 0). */
static float deadband(const st_smc_params* p, float u) {
  return (u > -p->deadband_pa && u < p->deadband_pa) ? 0.0f : u;
}

/* One step of eq. 7 in differences: (r, dr) = (r(k), r(k) - r(k-1)) -> (r(k+1), r(k+1) - r(k)).
 * r(k+1) = a1 r(k) + a2 r(k-1) with a1 + a2 = 1 - k_bar / c3, a2 = -c1 / c3. */
static void ref_advance(const st_smc* c, float* r, float* dr) {
  *dr = c->ac * *dr - c->kc * *r;
  *r += *dr;
}

/* Reference model (ST_SMC_REFERENCE_MODEL): the target is y_ref(k+1) + r(k+1), r the eq. 7
 * free response from the release at rest. Fills rf[j] = r(k+j) and df[j] = r(k+j) - r(k+j-1)
 * for j = 0..D+1 and advances (r, dr) by one period. */
static void ref_future(st_smc* c, unsigned D, float* rf, float* df) {
  float r = c->r, dr = c->dr;
  unsigned j;
  rf[0] = r;
  df[0] = dr;
  for (j = 1; j <= D + 1u; ++j) {
    ref_advance(c, &r, &dr);
    rf[j] = r;
    df[j] = dr;
  }
  c->r = rf[1];
  c->dr = df[1];
}

int st_smc_step(st_smc* c, float theta_rad, float theta_ref_next_rad, int has_applied,
                float u_applied_pa, float* u_pa) {
  const st_smc_params* p = &c->p;
  const unsigned n = p->n, m = p->m, D = p->input_delay;
  const float ys = p->y_scale, us = p->u_scale, uoff = p->u_offset;
  const float c1 = p->c1, c2 = p->c2, c3 = p->c3, kb = c->k_bar;
  float yc[ST_MAX_ORDER + 1];
  float rf[ST_MAX_DELAY + 2], df[ST_MAX_DELAY + 2];
  const int robust = p->variant == ST_SMC_ROBUST;
  const int refm = (p->options & ST_SMC_REFERENCE_MODEL) != 0;
  float dc, e, e1, E, s, s_sw, q, N, v_eq, sat, v_sw, u_cmd, u, rt, gf = 1.0f;
  unsigned i;
  if (!angle_ok(theta_rad, p->theta_limit)) return ST_BAD_THETA;
  if (!angle_ok(theta_ref_next_rad, p->theta_limit)) return ST_BAD_REF;
  if (has_applied) {
    if (!st_finite(u_applied_pa)) return ST_BAD_APPLIED;
    c->vh[0] = u_applied_pa * us - uoff; /* the newest realised input, v(k-1+D) */
  }
  memmove(c->th + 1, c->th, n * sizeof(float)); /* yh.pop(); yh.insert(0, y) */
  c->th[0] = theta_rad;
  /* Centred on y(k): yc[i] = y(k-i) - y(k), the difference taken in rad (exact for nearby
   * samples, Sterbenz) before the scaling, so the offset never enters: see the header. */
  yc[0] = 0.0f;
  for (i = 1; i <= n; ++i) yc[i] = (c->th[i] - theta_rad) * ys;
  /* (3) d_hat = y - sum A_i y(k-1-i) - sum B_j v(k-1-j) = dc + y (1 - sum A) */
  dc = -dot(p->A, yc + 1, n) - dot(p->B, c->vh + D, m);
  if (robust) {
    /* d_hat = (d(k-1) + d(k-2)) / 2, low-passed; kept centred on y(k) like dc: a value
     * centred on y(k-1) is re-centred by adding S1 (y(k-1) - y(k)) = S1 yc[1] */
    if (!c->have_d) { /* first step: mean and filter start at the raw value */
      c->have_d = 1;
      c->g = dc;
    } else {
      const float s1dy = c->one_minus_sum_a * yc[1];
      const float avg = 0.5f * (dc + (c->dc_prev + s1dy));
      if (p->dhat_weight < 1.0f) {
        const float gp = c->g + s1dy;
        c->g = gp + p->dhat_weight * (avg - gp);
      } else {
        c->g = avg;
      }
    }
    c->dc_prev = dc;
    dc = c->g; /* the estimate the law uses, centred */
  }
  if (c->ref_pending) { /* reference before the first step = the first one given */
    c->ref_pending = 0;
    c->ref = theta_ref_next_rad;
    c->e1 = c->e2 = (c->theta0 - theta_ref_next_rad) * ys;
  }
  if (refm && !c->r_started) { /* the reference model starts at rest at the release angle */
    c->r_started = 1;
    c->r = (c->theta0 - c->ref) * ys;
    c->dr = 0.0f;
    c->ref = c->theta0; /* target(0) = y(0): ref = theta0, rt = 0 */
    c->rt = 0.0f;
    c->e1 = c->e2 = 0.0f;
  }
  rt = c->rt;
  if (refm) ref_future(c, D, rf, df);
  /* e(k) = y - target(k); E = y - y_ref(k+1): the offsets cancel */
  e = (theta_rad - c->ref) * ys - rt;
  e1 = c->e1;
  E = (theta_rad - theta_ref_next_rad) * ys;
  if (c->first) {
    c->first = 0;
    s = 0.0f;
  } else {
    s = c1 * (c->e2 - e1) + kb * e1 + c3 * (e - e1); /* s(k-1) = c1 e2 + c2 e1 + c3 e */
  }
  if (D) {
    /* predict y(k+1..k+D) with d_hat held (centred), then place y(k+D+1) on s(k+D) = 0 */
    float yp[ST_MAX_ORDER];
    unsigned k;
    memcpy(yp, yc, n * sizeof(float)); /* yh[:-1] */
    for (k = 1; k <= D; ++k) {
      const float ahead = dot(p->A, yp, n) + dot(p->B, c->vh + (D - k), m);
      memmove(yp + 1, yp, (n - 1) * sizeof(float));
      yp[0] = ahead + dc;
    }
    q = dot(p->A, yp, n) + dot(p->B + 1, c->vh, m - 1) + dc;
    if (refm) {
      /* (q + E_t) + k1 e_d1 + k2 e_d with E_t = E - r(k+D+1), e_d = yp0 + E - r(k+D),
       * e_d1 = yp1 + E - r(k+D-1) (D > 1) or e (D = 1), written as differences of r */
      const float x = D > 1 ? yp[1] : (e - E) + rf[0];
      N = q + c->k2 * yp[0] + c->k1 * x + c->kq * (E - rf[D - 1]) - df[D + 1] -
          c->k2p1 * df[D];
    } else {
      /* c3 (q + E) + c1 e_d1 + c2 e_d, e_d = yp0 + E, e_d1 = yp1 + E (D > 1) or e (D = 1) */
      N = c3 * q + c2 * yp[0] + (D > 1 ? c1 * yp[1] : c1 * (e - E)) + kb * E;
    }
  } else {
    q = dot(p->A, yc, n) + dot(p->B + 1, c->vh, m - 1) + dc;
    if (refm) {
      const float Et = E - rf[1]; /* y - target(k+1) */
      N = q + c->k1 * (e1 - Et) + c->k2 * (e - Et) + c->kq * Et;
    } else {
      N = c3 * q + c1 * (e1 - E) + c2 * (e - E) + kb * E; /* c3 (q + E) + c1 e1 + c2 e */
    }
  }
  /* (11): -(q + E) / B0 - (c1 e1 + c2 e) / (c3 B0); with the reference model c = (k1, k2, 1) */
  v_eq = refm ? -N * c->inv_b0 : -N * c->inv_c3b0;
  if (robust) gf = gain_factor(c, s);
  s_sw = (p->options & ST_SMC_SWITCHING_AVERAGE) ? 0.5f * (s + c->s_prev) : s;
  c->s_prev = s;
  if (c->inv_delta != 0.0f) {
    const float r = s_sw * c->inv_delta;
    sat = r > 1.0f ? 1.0f : r < -1.0f ? -1.0f : r; /* (15) */
  } else {
    sat = s_sw > 0.0f ? 1.0f : s_sw < 0.0f ? -1.0f : 0.0f;
  }
  v_sw = -c->g_c3b0 * gf * sat;      /* (12) */
  u_cmd = (v_eq + v_sw + uoff) * c->inv_us; /* (13) [Pa] */
  u = clipf(u_cmd, p->u_lo, p->u_hi);
  if (robust) u = deadband(p, u); /* small commands vent both chambers: the valves rest */
  memmove(c->vh + 1, c->vh, (m + D - 1) * sizeof(float)); /* vh.pop(); vh.insert(0, ...) */
  c->vh[0] = u * us - uoff; /* the APPLIED input enters the regressors */
  c->e2 = e1;
  c->e1 = e;
  c->ref = theta_ref_next_rad;
  c->rt = refm ? rf[1] : 0.0f;
  c->s = s;
  c->d_hat = dc; /* centred: st_smc_signals adds y S1 */
  c->v_eq = v_eq;
  c->v_sw = v_sw;
  c->u_cmd = u_cmd;
  c->u = u;
  *u_pa = u;
  return ST_OK;
}

/* ---- PID with deadband --------------------------------------------------------------------- */
int st_pid_init(st_pid* c, const st_pid_params* p) {
  if (!all_finite(&p->dt, 8)) return 1;
  if (check_header(p->dt, p->u_lo, p->u_hi, p->theta_limit)) return 2;
  if (!(p->k1 >= 0.0f) || !(p->k2 >= 0.0f) || !(p->gain >= 0.0f) || !(p->epsilon >= 0.0f)) {
    return 3;
  }
  if (p->brake_only > 1 || p->anti_windup > 1) return 4;
  memset(c, 0, sizeof(*c));
  c->p = *p;
  c->inv_dt = 1.0f / p->dt;
  c->lo_eff = p->brake_only ? (p->u_lo > 0.0f ? p->u_lo : 0.0f) : p->u_lo;
  return 0;
}

void st_pid_reset(st_pid* c, float theta0_rad, int has_ref, float theta_ref_rad) {
  c->theta0 = theta0_rad;
  c->ref_pending = !has_ref;
  c->ref = has_ref ? theta_ref_rad : 0.0f;
  c->e_prev = c->ref - theta0_rad;
  c->integral = 0.0f;
  c->sigma = c->u_raw = c->u = 0.0f;
}

int st_pid_step(st_pid* c, float theta_rad, float theta_ref_next_rad, float* u_pa) {
  const st_pid_params* p = &c->p;
  float e, pd, integral, sigma, u_raw, u;
  if (!angle_ok(theta_rad, p->theta_limit)) return ST_BAD_THETA;
  if (!angle_ok(theta_ref_next_rad, p->theta_limit)) return ST_BAD_REF;
  if (c->ref_pending) {
    c->ref_pending = 0;
    c->ref = theta_ref_next_rad;
    c->e_prev = theta_ref_next_rad - c->theta0;
  }
  e = c->ref - theta_rad;
  pd = (e - c->e_prev) * c->inv_dt + p->k1 * e;
  integral = c->integral + e * p->dt;
  sigma = pd + p->k2 * integral;
  if (p->anti_windup) {
    const float push = p->gain * p->k2 * e; /* sign of the integration's effect on u */
    u_raw = p->gain * sigma;
    if ((u_raw > p->u_hi && push > 0.0f) || (u_raw < c->lo_eff && push < 0.0f)) {
      integral = c->integral;
      sigma = pd + p->k2 * integral;
    }
  }
  u_raw = p->gain * sigma;
  if (sigma <= p->epsilon && sigma >= -p->epsilon) {
    u = 0.0f; /* deadband */
  } else if (sigma < 0.0f && p->brake_only) {
    u = 0.0f;
  } else {
    u = clipf(u_raw, p->u_lo, p->u_hi);
  }
  c->integral = integral;
  c->e_prev = e;
  c->ref = theta_ref_next_rad;
  c->sigma = sigma;
  c->u_raw = u_raw;
  c->u = u;
  *u_pa = u;
  return ST_OK;
}

/* ---- Tracking SMC feedback (controllers/smc_tracking.py) ----------------------------------- */
int st_track_init(st_track* c, const st_track_params* p) {
  if (!all_finite(&p->dt, 8)) return 1;
  if (check_header(p->dt, p->u_lo, p->u_hi, p->theta_limit)) return 2;
  if (!(p->lambda >= 0.0f) || !(p->phi > 0.0f) || !(p->K >= 0.0f) || !(p->deadband_pa >= 0.0f)) {
    return 3;
  }
  if (p->span < 1 || p->span > 3 || p->reserved[0] || p->reserved[1] || p->reserved[2]) return 4;
  memset(c, 0, sizeof(*c));
  c->p = *p;
  return 0;
}

void st_track_reset(st_track* c, float theta0_rad, float u0_pa) {
  c->count = 0;
  c->u_ff_next = u0_pa;
  c->target_next = theta0_rad;
  c->e = c->s = c->u_ff = c->u_sw = 0.0f;
  c->u_cmd = c->u = u0_pa;
}

int st_track_set_next(st_track* c, float u_ff_pa, float target_rad) {
  if (!angle_ok(target_rad, c->p.theta_limit)) return ST_BAD_REF;
  if (!st_finite(u_ff_pa)) return ST_BAD_APPLIED;
  c->u_ff_next = u_ff_pa;
  c->target_next = target_rad;
  return ST_OK;
}

int st_track_step(st_track* c, float theta_rad, float* u_pa) {
  const st_track_params* p = &c->p;
  const float e = theta_rad - c->target_next;
  float de = 0.0f, s, x, sat, u_sw, u_cmd, u;
  if (!angle_ok(theta_rad, p->theta_limit)) return ST_BAD_THETA;
  if (c->count) de = (e - c->eh[c->count - 1]) / ((float)c->count * p->dt);
  s = de + p->lambda * e;
  x = s / p->phi;
  sat = x > 1.0f ? 1.0f : x < -1.0f ? -1.0f : x;
  u_sw = -p->K * sat;
  u_cmd = c->u_ff_next + u_sw;
  u = clipf(u_cmd, p->u_lo, p->u_hi);
  if (u > -p->deadband_pa && u < p->deadband_pa) u = 0.0f; /* the valves rest */
  memmove(c->eh + 1, c->eh, (sizeof(c->eh) / sizeof(c->eh[0]) - 1) * sizeof(float));
  c->eh[0] = e;
  if (c->count < p->span) ++c->count;
  c->e = e;
  c->s = s;
  c->u_ff = c->u_ff_next;
  c->u_sw = u_sw;
  c->u_cmd = u_cmd;
  c->u = u;
  *u_pa = u;
  return ST_OK;
}

void st_track_signals(const st_track* c, float* out) {
  out[0] = c->e;
  out[1] = c->s;
  out[2] = c->u_ff;
  out[3] = c->u_sw;
  out[4] = c->u_cmd;
  out[5] = c->u;
}
