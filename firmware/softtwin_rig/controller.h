/* softtwin on-board controllers in plain C, float32 (AVR: float == double == IEEE single).
 *
 * Ports of controllers/smc.py (SmcController.reset/step), controllers/pid.py
 * (PidController.reset/step) and the feedback of controllers/smc_tracking.py (TrackingSmc); the SMC is written in increments for float32 (controller.c).
 * The host build (gcc, SSE float, -ffp-contract=off) and the AVR build round alike. The parameter
 * structs are the byte image the host uploads with CTRL_PARAMS (docs/rig-protocol.md, sec. 8):
 * little-endian IEEE-754 float32 first, then the u8 fields; no padding on either target.
 * No heap, no libm (the board computes the signed angle with cosf in rig_onboard.cpp).
 */
#ifndef SOFTTWIN_CONTROLLER_H
#define SOFTTWIN_CONTROLLER_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define ST_MAX_ORDER 8 /* max ARX orders n (A) and m (B) */
#define ST_MAX_DELAY 5 /* max input delay D [periods], as SmcParams.input_delay */

enum { ST_KIND_SMC = 1, ST_KIND_PID = 2, ST_KIND_TRACK = 3 };
enum { ST_SMC_PAPER = 0, ST_SMC_ROBUST = 1 };
/* st_smc_params.options bits (image bytes 136..): independent of the variant, as in SmcParams */
enum { ST_SMC_REFERENCE_MODEL = 0x01, ST_SMC_SWITCHING_AVERAGE = 0x02 };
#define ST_SMC_IMAGE_LEGACY 132 /* the image before the options (reference model off) */
enum { ST_OK = 0, ST_BAD_THETA = 1, ST_BAD_REF = 2, ST_BAD_APPLIED = 3 };

/* SMC parameters (140 bytes; the 132-byte image of firmware 0.1 is its first 132 bytes, the
 * rest read as 0). Model units: y = theta * y_scale - y_offset, v = u * u_scale - u_offset
 * (y_scale: model y unit per rad, u_scale: model u unit per Pa). c1..c3: the discretised
 * target impedance (eq. 7) from m, b, k_bar and dt. G, delta: switching gain and boundary
 * width in model units of s (SmcController._G, _delta). */
typedef struct {
  float dt;          /* control period [s]; must equal the board's telemetry period */
  float u_lo, u_hi;  /* command limits [Pa] */
  float theta_limit; /* plausible |theta|, |theta_ref| [rad] */
  float y_scale, u_scale, y_offset, u_offset;
  float c1, c2, c3;
  float G, delta;
  float A[ST_MAX_ORDER]; /* A_0..A_{n-1}; unused entries 0 */
  float B[ST_MAX_ORDER]; /* B_0..B_{m-1}; unused entries 0 */
  /* variant 1 (robust, controllers/smc.py): d_hat = two-sample mean of eq. 3, low-passed with
   * weight dhat_weight = Ts / (tau + Ts) (1: none); G times gain_decay at each sign change of
   * s; |u| < deadband_pa gives u = 0. Ignored by variant 0 (the paper's law). */
  float dhat_weight, gain_decay, deadband_pa;
  uint8_t n, m, input_delay, variant; /* variant: ST_SMC_PAPER or ST_SMC_ROBUST */
  /* options & ST_SMC_REFERENCE_MODEL: track the eq. 7 free response r(k) from the release (a
   * deviation placed on e(k+1) = 2 q e(k) - q^2 e(k-1), q = tracking_pole in [0, 1));
   * options & ST_SMC_SWITCHING_AVERAGE: u_sw from (s(k-1) + s(k-2)) / 2. */
  float tracking_pole;
  uint8_t options, reserved[3]; /* reserved: 0 */
} st_smc_params;

/* PID with deadband parameters (36 bytes), controllers/pid.py PidParams. */
typedef struct {
  float dt;          /* Ts [s] */
  float u_lo, u_hi;  /* command limits [Pa] */
  float theta_limit; /* [rad] */
  float k1, k2;      /* [1/s], [1/s^2] */
  float gain;        /* [Pa / (rad/s)] */
  float epsilon;     /* deadband on |sigma| [rad/s] */
  uint8_t brake_only, anti_windup, reserved[2];
} st_pid_params;

/* Tracking SMC feedback (36 bytes), controllers/smc_tracking.py TrackingSmc: the board runs
 * only the measured part of the law; the host computes the feedforward u_ff(k) [Pa, with the
 * model's u_offset] and the delayed target r(k - L) [rad] (no measurement in them) and sends
 * them one step ahead in the 12-byte CTRL_REF (st_track_set_next). Per step:
 *   e = theta - target; de = (e - e(k-n)) / (n dt), n = min(k, span) (de = 0 at k = 0);
 *   s = de + lambda e; u = clip(u_ff - K sat(s / phi), u_lo, u_hi); |u| < deadband_pa: 0. */
typedef struct {
  float dt;          /* control period [s] */
  float u_lo, u_hi;  /* command limits [Pa] */
  float theta_limit; /* plausible |theta|, |target| [rad] */
  float lambda;      /* surface slope [1/s] */
  float phi;         /* boundary layer [rad/s], > 0 */
  float K;           /* switching gain k_d phi [Pa] */
  float deadband_pa; /* [Pa] */
  uint8_t span, reserved[3]; /* span: derivative span 1..3 [periods]; reserved: 0 */
} st_track_params;

typedef struct {
  st_track_params p;
  float eh[3];                /* e(k-1), e(k-2), e(k-3) [rad] */
  float u_ff_next, target_next; /* the next step's feedforward [Pa] and target [rad] */
  uint8_t count;              /* past errors held (<= span) */
  float e, s, u_ff, u_sw, u_cmd, u; /* signals of the last step: rad, rad/s, Pa */
} st_track;

typedef struct {
  st_smc_params p;
  float inv_b0, inv_c3b0, inv_delta, g_c3b0, k_bar, one_minus_sum_a;
  float th[ST_MAX_ORDER + 1];                /* theta(k), ..., theta(k-n) [rad] */
  float vh[ST_MAX_ORDER + ST_MAX_DELAY];     /* v(k+D-1), ..., v(k-m) */
  float theta0, ref, e1, e2; /* [rad], theta_ref(k) [rad], e(k-1), e(k-2) [model units] */
  uint8_t first, ref_pending;
  /* signals of the last step (model units, as SmcController._sig; d_hat centred on y(k):
   * st_smc_signals gives the value) */
  float s, d_hat, v_eq, v_sw, u_cmd, u;
  /* robust variant: centred previous raw d_hat, centred filtered d_hat, s(k-2), gain factor */
  float dc_prev, g, s_prev, gfac;
  uint8_t have_d;
  /* reference model: k1 = q^2, k2 = -2 q, kq = (1 - q)^2 (the deviation's law); kc = k_bar /
   * c3, ac = c1 / c3 (eq. 7 in differences); r(k), r(k) - r(k-1) [model units]; rt: the part
   * of the stored target (ref [rad] + rt) that is not the reference; r_started */
  float k1, k2, k2p1, kq, kc, ac, r, dr, rt;
  float inv_us; /* 1 / u_scale */
  uint8_t r_started;
} st_smc;

typedef struct {
  st_pid_params p;
  float inv_dt, lo_eff, theta0, ref, e_prev, integral;
  uint8_t ref_pending;
  float sigma, u_raw, u; /* signals of the last step */
} st_pid;

/* Validate and take the parameters; 0 on success, else the 1-based index of the first bad
 * field group (see controller.c). */
int st_smc_init(st_smc* c, const st_smc_params* p);
void st_smc_reset(st_smc* c, float theta0_rad, float u0_pa, int has_ref, float theta_ref_rad);
/* u(k) [Pa] into *u_pa; has_applied/u_applied_pa: SmcController.step's u_applied_prev. */
int st_smc_step(st_smc* c, float theta_rad, float theta_ref_next_rad, int has_applied,
                float u_applied_pa, float* u_pa);

int st_pid_init(st_pid* c, const st_pid_params* p);
void st_pid_reset(st_pid* c, float theta0_rad, int has_ref, float theta_ref_rad);
int st_pid_step(st_pid* c, float theta_rad, float theta_ref_next_rad, float* u_pa);

int st_track_init(st_track* c, const st_track_params* p);
/* At rest at theta0 under u0: until the first st_track_set_next the step uses u_ff = u0 and
 * target = theta0. */
void st_track_reset(st_track* c, float theta0_rad, float u0_pa);
/* The next step's feedforward [Pa] and target [rad] (the 12-byte CTRL_REF); ST_BAD_REF when
 * the target is outside theta_limit or u_ff is not finite (nothing taken). */
int st_track_set_next(st_track* c, float u_ff_pa, float target_rad);
int st_track_step(st_track* c, float theta_rad, float* u_pa);
/* Signals of the last tracking step into out[6]: e [rad], s [rad/s], u_ff, u_sw, u_cmd, u [Pa]. */
void st_track_signals(const st_track* c, float* out);

/* Signals of the last SMC step into out[6] (model units, as SmcController._sig): s, d_hat,
 * v_eq, v_sw, u_cmd [Pa], u [Pa]. */
void st_smc_signals(const st_smc* c, float* out);

unsigned st_smc_params_size(void);
unsigned st_pid_params_size(void);
unsigned st_track_params_size(void);
unsigned st_smc_state_size(void); /* for hosts that allocate the state (ctypes tests) */
unsigned st_pid_state_size(void);
unsigned st_track_state_size(void);

#ifdef __cplusplus
}
#endif
#endif
