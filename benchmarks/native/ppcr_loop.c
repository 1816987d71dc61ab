/* ppcr_loop.c -- the closed loop of ppcr_jax/oracle/mjc.py, written in C against MuJoCo C.
 *
 * The speed peer a speed-minded user would write: controller "proposed", law (27)-(28) of
 * Doulgeri, Karayiannidis et al., with the feed-forward "full" (28)
 *     u = M q̈_r + C(q, q̇) q̇_r + g_scale·G − K_v (q̇ − q̇_r)
 * or "gravity"
 *     u = −K_v s_q + g_scale·G,   s_q = q̇ − q̇_r,
 * the tanh force pulse and the spring wall of core.signals, stepped by MuJoCo C's
 * semi-implicit Euler, many rollouts split over POSIX threads (one mjData per thread, one
 * rollout per task). Every quantity is the oracle's, from the same MuJoCo C functions:
 *
 *   mj_step1 (position + velocity stages, = the oracle's mj_fwdPosition + mj_fwdVelocity)
 *   p = site_xpos, J = mj_jacSite (translational rows), J̇·v = mj_jacDot (cvel at the real q̇),
 *   b(q, w) = C(q, w)w + G(q) by mj_comVel + mj_rne(flg_acc = 0) at the velocity w,
 *   C(q, q̇)·v = ¼[b(q, q̇ + v) − b(q, q̇ − v)] (polarisation), G = b(q, 0), M·x = mj_mulM;
 *   ctrl = u, qfrc_applied = Jᵀ F_ext, then mj_step2 (actuation, acceleration, Euler).
 *
 * mj_step1 + controller + mj_step2 is the oracle's stages() + controller + mj_step without
 * the second, identical, position/velocity pass (the controller puts q̇ and the com
 * velocities back after its mj_rne calls, so mj_step2 sees the state mj_step1 left).
 * One control period = one physics step (substeps = 1). The state at the start of period i
 * has t = i·h; what is recorded is that state and the control computed from it.
 *
 * Usage:
 *   ppcr_loop MODEL SITE N_STEPS PARAMS OUT FEEDFORWARD THREADS [N_TRAJ [REPEATS]]
 *     MODEL        .mjb (mj_saveModel: exact) or MJCF .xml; its opt.timestep is h [s]
 *     SITE         end-effector site name
 *     N_STEPS      control periods per rollout
 *     PARAMS       binary float64 file (layout below, written by build.py)
 *     OUT          binary float64 output file (layout below)
 *     FEEDFORWARD  "full" or "gravity"
 *     THREADS      worker threads (clamped to the number of rollouts)
 *     N_TRAJ       record p(t) of the first N_TRAJ rollouts (default 1)
 *     REPEATS      run all rollouts this many times; the best wall time is reported
 *                  (default 1; the results are those of the last repeat)
 *   stdout: one JSON line {"wall_s": best, "wall_s_all": [...], "cpu_s": ..., ...}.
 *
 * PARAMS: 8 header doubles (PARAMS_MAGIC, PARAMS_VERSION, n_rollouts, nq, nv, record_len,
 * 0, 0), then n_rollouts records of record_len = 44 + nv + nq doubles, in this order
 * (gains broadcast to the three task axes):
 *   k[3] k_s[3] rho0[3] rho_inf[3] l[3] | kv[nv] | g_scale | q0[nq] |
 *   task: p0[3] pf[3] duration | impact: amplitude direction[3] t_on t_off steepness |
 *   wall: stiffness point[3] normal[3] t_on t_off mass retreat_delay retreat_speed |
 *   contact_threshold | damping (λ of J⁺)
 * OUT: 8 header doubles (OUT_MAGIC, n_rollouts, n_steps, n_traj, NRES, best wall s, 0, 0),
 * n_rollouts × NRES doubles (max|e| and max|ξ| on the disturbance axis from its onset on,
 * max|ξ_i| and max|e_i| over all axes and times, diverged 0/1, MuJoCo warnings), then
 * n_traj × n_steps × 3 doubles p(t) [m].
 *
 * Units: m, s, N, N·m, rad. Hinge arms: nq = nv = nu, task space 3.
 */

#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <mujoco/mujoco.h>

#define PARAMS_MAGIC 20262715.0
#define PARAMS_VERSION 1.0
#define OUT_MAGIC 20262716.0
#define NRES 6
/* The engine's divergence rule (core.types.MAX_JOINT_SPEED) [rad/s]. */
#define MAX_JOINT_SPEED 1.0e3
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

/* ------------------------------------------------------------------- one rollout's inputs */

typedef struct {
  double k[3], k_s[3], rho0[3], rho_inf[3], l[3]; /* gains of (27), per task axis */
  const double* kv;                               /* K_v diagonal (nv) [N·m·s/rad] */
  double g_scale;                                 /* controller's gravity model g_scale·G */
  const double* q0;                               /* start configuration (nq) [rad] */
  double p0[3], pf[3], duration;                  /* the quintic task [m, m, s] */
  double amp, dir[3], t_on, t_off, steep;         /* the tanh pulse [N, -, s, s, 1/s] */
  double w_k, w_point[3], w_normal[3], w_t_on, w_t_off, w_mass, w_delay, w_speed; /* wall */
  double contact_threshold; /* ‖F‖ above which "contact begins" [N] */
  double damping;           /* λ of J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ [m] */
} Params;

static int record_len(int nq, int nv) { return 44 + nv + nq; }

/* Unpack one record (layout in the file header comment). */
static void unpack(const double* r, int nq, int nv, Params* P) {
  const double* x = r;
  for (int a = 0; a < 3; a++) P->k[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->k_s[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->rho0[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->rho_inf[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->l[a] = x[a];
  x += 3;
  P->kv = x;
  x += nv;
  P->g_scale = *x++;
  P->q0 = x;
  x += nq;
  for (int a = 0; a < 3; a++) P->p0[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->pf[a] = x[a];
  x += 3;
  P->duration = *x++;
  P->amp = *x++;
  for (int a = 0; a < 3; a++) P->dir[a] = x[a];
  x += 3;
  P->t_on = *x++;
  P->t_off = *x++;
  P->steep = *x++;
  P->w_k = *x++;
  for (int a = 0; a < 3; a++) P->w_point[a] = x[a];
  x += 3;
  for (int a = 0; a < 3; a++) P->w_normal[a] = x[a];
  x += 3;
  P->w_t_on = *x++;
  P->w_t_off = *x++;
  P->w_mass = *x++;
  P->w_delay = *x++;
  P->w_speed = *x++;
  P->contact_threshold = *x++;
  P->damping = *x++;
}

static double dot3(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* ------------------------------------------------------------ the law: signals, (3), (27) */

/* The desired quintic p_d = p0 + (pf − p0)(10s³ − 15s⁴ + 6s⁵), s = t/T, with ṗ_d, p̈_d,
 * held at pf after T (and at p0 before 0) -- the oracle's _quintic. */
static void quintic(double t, const Params* P, double pd[3], double pd_dot[3],
                    double pd_ddot[3]) {
  double T = P->duration > 1e-12 ? P->duration : 1e-12;
  double s = t / T;
  s = s < 0.0 ? 0.0 : (s > 1.0 ? 1.0 : s);
  double pos = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
  double vel = 0.0, acc = 0.0;
  if (0.0 <= t && t <= T) {
    vel = 30.0 * s * s * (1.0 - 2.0 * s + s * s) / T;
    acc = 60.0 * s * (1.0 - 3.0 * s + 2.0 * s * s) / (T * T);
  }
  for (int a = 0; a < 3; a++) {
    double dp = P->pf[a] - P->p0[a];
    pd[a] = P->p0[a] + dp * pos;
    pd_dot[a] = dp * vel;
    pd_ddot[a] = dp * acc;
  }
}

/* Performance function (3) ρ(t) = (ρ0 − ρ∞)e^{−lt} + ρ∞ on axis a, with α = −ρ̇/ρ and
 * α̇ = −(ρ̈ρ − ρ̇²)/ρ² (defined after (14)). */
static void performance(double t, const Params* P, int a, double* rho, double* alpha,
                        double* alpha_dot) {
  double l = P->l[a];
  double a0 = (P->rho0[a] - P->rho_inf[a]) * exp(-l * t);
  double r = a0 + P->rho_inf[a];
  double rd = -l * a0;
  double rdd = l * l * a0;
  *rho = r;
  *alpha = -rd / r;
  *alpha_dot = -(rdd * r - rd * rd) / (r * r);
}

/* h(ξ) = (π/4) sin(πξ) for |ξ| < 1, 0 outside (13), and h'(ξ) = (π²/4) cos(πξ) on D. */
static void h_sine(double xi, double* h, double* hp) {
  if (fabs(xi) < 1.0) {
    *h = 0.25 * M_PI * sin(M_PI * xi);
    *hp = 0.25 * M_PI * M_PI * cos(M_PI * xi);
  } else {
    *h = 0.0;
    *hp = 0.0;
  }
}

/* Reference velocity (27) per task axis and its closed-form time derivative:
 *   v_r = ṗ_d − (α + k_s) e − k h(ξ),
 *   v̇_r = p̈_d − α̇ e − (α + k_s) ė − k h'(ξ) ξ̇,   ξ = e/ρ,  ξ̇ = (ė + α e)/ρ. */
static void reference_velocity(double t, const Params* P, const double e[3],
                               const double e_dot[3], const double pd_dot[3],
                               const double pd_ddot[3], double vr[3], double vr_dot[3],
                               double rho[3]) {
  for (int a = 0; a < 3; a++) {
    double r, al, ad, h, hp;
    performance(t, P, a, &r, &al, &ad);
    double xi = e[a] / r;
    h_sine(xi, &h, &hp);
    vr[a] = pd_dot[a] - (al + P->k_s[a]) * e[a] - P->k[a] * h;
    double xi_dot = (e_dot[a] + al * e[a]) / r;
    vr_dot[a] = pd_ddot[a] - ad * e[a] - (al + P->k_s[a]) * e_dot[a] - P->k[a] * hp * xi_dot;
    rho[a] = r;
  }
}

/* Damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹: J (3 × nv, row-major) → Jp (nv × 3), by a
 * Cholesky factorisation of the 3 × 3 SPD matrix A = JJᵀ + λ²I (the oracle: LU solve). */
static void damped_pinv(const double* J, int nv, double lam, double* Jp) {
  double A[3][3], L[3][3] = {{0}};
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      double s = 0.0;
      for (int k = 0; k < nv; k++) s += J[i * nv + k] * J[j * nv + k];
      A[i][j] = s + (i == j ? lam * lam : 0.0);
    }
  for (int j = 0; j < 3; j++) {
    double d = A[j][j];
    for (int k = 0; k < j; k++) d -= L[j][k] * L[j][k];
    L[j][j] = sqrt(d);
    for (int i = j + 1; i < 3; i++) {
      double r = A[i][j];
      for (int k = 0; k < j; k++) r -= L[i][k] * L[j][k];
      L[i][j] = r / L[j][j];
    }
  }
  /* Column c of Jp = row c of J solved against A: Jp[c][:] = (A⁻¹ J[:, c])ᵀ. */
  for (int c = 0; c < nv; c++) {
    double y[3], x[3];
    for (int i = 0; i < 3; i++) {
      double r = J[i * nv + c];
      for (int k = 0; k < i; k++) r -= L[i][k] * y[k];
      y[i] = r / L[i][i];
    }
    for (int i = 2; i >= 0; i--) {
      double r = y[i];
      for (int k = i + 1; k < 3; k++) r -= L[k][i] * x[k];
      x[i] = r / L[i][i];
    }
    for (int i = 0; i < 3; i++) Jp[c * 3 + i] = x[i];
  }
}

/* ---------------------------------------------------------------- the disturbance signals */

/* Impact pulse + wall spring (core.signals.external_force) at time t and site position p:
 *   F = (A/2)(tanh(s(t − t_on)) − tanh(s(t − t_off)))·n
 *     + [t_on^w ≤ t < t_off^w] k_w max(0, (point − surface·normal − p)·normal)·normal;
 * ``surface`` [m] is how far the wall's surface has moved away along −normal. */
static void external_force(double t, const double p[3], const Params* P, double surface,
                           double F[3]) {
  double s = P->steep;
  double mag = 0.5 * P->amp * (tanh(s * (t - P->t_on)) - tanh(s * (t - P->t_off)));
  for (int a = 0; a < 3; a++) F[a] = mag * P->dir[a];
  if (P->w_t_on <= t && t < P->w_t_off) {
    double gap[3];
    for (int a = 0; a < 3; a++) gap[a] = P->w_point[a] - surface * P->w_normal[a] - p[a];
    double depth = dot3(gap, P->w_normal);
    depth = depth > 0.0 ? depth : 0.0;
    for (int a = 0; a < 3; a++) F[a] += P->w_k * depth * P->w_normal[a];
  }
}

/* The body behind the wall over one physics step h (semi-implicit Euler): m s̈ = F·n
 * (mass 0: fixed), walking away at retreat_speed from retreat_delay after the first
 * contact (the oracle's _surface). state = (s [m], ṡ [m/s]). */
static void surface_step(double* s, double* sd, const double F[3], double t, double t_contact,
                         const Params* P, double h) {
  double acc = P->w_mass > 0.0 ? dot3(F, P->w_normal) / P->w_mass : 0.0;
  if (t >= t_contact + P->w_delay)
    *sd = P->w_speed;
  else
    *sd = *sd + h * acc;
  *s = *s + h * *sd;
}

/* --------------------------------------------------------- MuJoCo C terms of the law (28) */

typedef struct {
  const mjModel* m;
  mjData* d;
  int sid, bid, nv, nq;
  double *J, *Jd, *Jp, *qr, *qr_ddot, *G, *c, *b_plus, *b_minus, *w, *Mx, *u, *q, *qd;
} Work;

/* RNE bias b(q, w) = C(q, w)w + G(q) at an arbitrary velocity w: qvel = w, mj_comVel,
 * mj_rne(flg_acc = 0). Leaves qvel = w and its com velocities: call restore_velocity. */
static void bias(Work* W, const double* w, double* out) {
  mju_copy(W->d->qvel, w, W->nv);
  mj_comVel(W->m, W->d);
  mj_rne(W->m, W->d, 0, out);
}

/* Put back the real q̇ and its com velocities (cvel, cdof_dot) after bias calls. */
static void restore_velocity(Work* W) {
  mju_copy(W->d->qvel, W->qd, W->nv);
  mj_comVel(W->m, W->d);
}

/* G(q) = b(q, 0). */
static void gravity(Work* W, double* G) {
  mju_zero(W->w, W->nv);
  bias(W, W->w, G);
}

/* C(q, q̇)·v = ¼[b(q, q̇ + v) − b(q, q̇ − v)] by polarisation (gravity cancels; exact,
 * because b is quadratic in w with symmetric Christoffel coefficients). */
static void coriolis_times(Work* W, const double* v, double* out) {
  int nv = W->nv;
  for (int i = 0; i < nv; i++) W->w[i] = W->qd[i] + v[i];
  bias(W, W->w, W->b_plus);
  for (int i = 0; i < nv; i++) W->w[i] = W->qd[i] - v[i];
  bias(W, W->w, W->b_minus);
  for (int i = 0; i < nv; i++) out[i] = 0.25 * (W->b_plus[i] - W->b_minus[i]);
}

/* J̇(q, q̇)·v at the site point by mj_jacDot (needs cvel at the real q̇: call before any
 * bias call or after restore_velocity). */
static void jdot_times(Work* W, const double* v, double out[3]) {
  mj_jacDot(W->m, W->d, W->Jd, NULL, W->d->site_xpos + 3 * W->sid, W->bid);
  mju_mulMatVec(out, W->Jd, v, 3, W->nv);
}

/* ----------------------------------------------------------------- the controller (27)-(28) */

/* u of the proposed law at time t from the state mj_step1 left (p, J of the site):
 * q̇_r = J⁺v_r, s_q = q̇ − q̇_r, u = −K_v s_q + g_scale·G, plus M q̈_r + C(q, q̇)q̇_r with
 * q̈_r = J⁺(v̇_r − J̇q̇_r) for the full feed-forward (28). Writes e, ρ (3,) for the report. */
static void proposed(Work* W, const Params* P, double t, const double p[3], int full,
                     double e[3], double rho[3]) {
  int nv = W->nv;
  double pd[3], pd_dot[3], pd_ddot[3], e_dot[3], vr[3], vr_dot[3], jd_qr[3], a3[3];
  quintic(t, P, pd, pd_dot, pd_ddot);
  mju_mulMatVec(e_dot, W->J, W->qd, 3, nv); /* ṗ = J q̇ */
  for (int a = 0; a < 3; a++) {
    e[a] = p[a] - pd[a];
    e_dot[a] -= pd_dot[a];
  }
  reference_velocity(t, P, e, e_dot, pd_dot, pd_ddot, vr, vr_dot, rho); /* (27) */
  damped_pinv(W->J, nv, P->damping, W->Jp);
  mju_mulMatVec(W->qr, W->Jp, vr, nv, 3); /* q̇_r = J⁺ v_r */
  if (full) jdot_times(W, W->qr, jd_qr);  /* before the bias calls move cvel */
  gravity(W, W->G);
  for (int i = 0; i < nv; i++)
    W->u[i] = -P->kv[i] * (W->qd[i] - W->qr[i]) + P->g_scale * W->G[i];
  if (full) {
    for (int a = 0; a < 3; a++) a3[a] = vr_dot[a] - jd_qr[a];
    mju_mulMatVec(W->qr_ddot, W->Jp, a3, nv, 3); /* q̈_r = J⁺(v̇_r − J̇ q̇_r) */
    mj_mulM(W->m, W->d, W->Mx, W->qr_ddot);      /* M q̈_r */
    coriolis_times(W, W->qr, W->c);              /* C(q, q̇) q̇_r */
    for (int i = 0; i < nv; i++) W->u[i] += W->Mx[i] + W->c[i];
  }
  restore_velocity(W);
}

/* ---------------------------------------------------------------------------- the rollout */

typedef struct {
  double max_e, max_xi, max_xi_all, max_e_all, diverged, warnings;
} Result;

/* One rollout of n_steps control periods; p(t) into traj (n_steps × 3) if not NULL. The
 * summary is the engine's (engine.loop._summary_update): |e·n|, |ξ·n| from the onset t0
 * of the disturbance on its axis n (the pulse's, or the wall's when the pulse is off). */
static void rollout(Work* W, const Params* P, int n_steps, int full, double* traj,
                    Result* R) {
  const mjModel* m = W->m;
  mjData* d = W->d;
  int nv = W->nv, nq = W->nq;
  double h = m->opt.timestep;
  const double* n_ax = P->amp != 0.0 ? P->dir : P->w_normal;
  double t0 = P->amp != 0.0 ? P->t_on : P->w_t_on;
  double t_contact = INFINITY, env_s = 0.0, env_sd = 0.0;
  int diverged = 0;
  memset(R, 0, sizeof(*R));

  mj_resetData(m, d);
  mju_copy(d->qpos, P->q0, nq);
  for (int i = 0; i < n_steps; i++) {
    double t = i * h, p[3], F[3], e[3], rho[3], xi[3];
    mj_step1(m, d); /* position and velocity stages at the period's state */
    mju_copy(W->q, d->qpos, nq);
    mju_copy(W->qd, d->qvel, nv);
    mju_copy3(p, d->site_xpos + 3 * W->sid);
    mj_jacSite(m, d, W->J, NULL, W->sid);

    external_force(t, p, P, env_s, F);
    if (isinf(t_contact) && sqrt(dot3(F, F)) > P->contact_threshold) t_contact = t;
    surface_step(&env_s, &env_sd, F, t, t_contact, P, h);

    proposed(W, P, t, p, full, e, rho);

    /* the summary of this period's state */
    for (int a = 0; a < 3; a++) xi[a] = e[a] / rho[a];
    if (t >= t0) {
      double ea = fabs(dot3(e, n_ax)), xa = fabs(dot3(xi, n_ax));
      if (ea > R->max_e) R->max_e = ea;
      if (xa > R->max_xi) R->max_xi = xa;
    }
    for (int a = 0; a < 3; a++) {
      if (fabs(xi[a]) > R->max_xi_all) R->max_xi_all = fabs(xi[a]);
      if (fabs(e[a]) > R->max_e_all) R->max_e_all = fabs(e[a]);
    }
    if (traj) mju_copy3(traj + 3 * i, p);

    mju_copy(d->ctrl, W->u, nv);
    mju_mulMatTVec(d->qfrc_applied, W->J, F, 3, nv); /* qfrc_applied = Jᵀ F */
    mj_step2(m, d);                                 /* actuation, q̈, semi-implicit Euler */

    /* (NaN compares false, so the speed test also catches a non-finite q̇.) */
    int ok = !diverged;
    for (int j = 0; ok && j < nv; j++) ok = fabs(d->qvel[j]) < MAX_JOINT_SPEED;
    for (int j = 0; ok && j < nq; j++) ok = isfinite(d->qpos[j]);
    if (!ok) { /* frozen at the last good state, like the engine */
      diverged = 1;
      mju_copy(d->qpos, W->q, nq);
      mju_copy(d->qvel, W->qd, nv);
    }
  }
  R->diverged = diverged;
  for (int k = 0; k < mjNWARNING; k++) R->warnings += d->warning[k].number;
}

/* ------------------------------------------------------------------------------ threads */

typedef struct {
  const mjModel* m;
  int sid, bid, nq, nv, n_steps, full, n_rollouts, n_traj, rec;
  const double* records;
  Result* results;
  double* traj;
  atomic_int next;
} Job;

typedef struct {
  Job* job;
  Work work;
} Worker;

static void* worker_main(void* arg) {
  Worker* wk = (Worker*)arg;
  Job* job = wk->job;
  for (;;) {
    int r = atomic_fetch_add(&job->next, 1);
    if (r >= job->n_rollouts) break;
    Params P;
    unpack(job->records + (size_t)r * job->rec, job->nq, job->nv, &P);
    double* tr = r < job->n_traj ? job->traj + (size_t)r * job->n_steps * 3 : NULL;
    rollout(&wk->work, &P, job->n_steps, job->full, tr, job->results + r);
  }
  return NULL;
}

static void work_init(Work* W, const Job* job) {
  int nv = job->nv;
  W->m = job->m;
  W->d = mj_makeData(job->m);
  W->sid = job->sid;
  W->bid = job->bid;
  W->nv = nv;
  W->nq = job->nq;
  double** bufs[] = {&W->J, &W->Jd, &W->Jp,      &W->qr, &W->qr_ddot, &W->G, &W->c,
                     &W->b_plus, &W->b_minus, &W->w, &W->Mx, &W->u, &W->q, &W->qd};
  for (size_t i = 0; i < sizeof(bufs) / sizeof(bufs[0]); i++)
    *bufs[i] = calloc((size_t)3 * (nv > job->nq ? nv : job->nq), sizeof(double));
}

static void work_free(Work* W) {
  double* bufs[] = {W->J, W->Jd, W->Jp, W->qr, W->qr_ddot, W->G, W->c,
                    W->b_plus, W->b_minus, W->w, W->Mx, W->u, W->q, W->qd};
  for (size_t i = 0; i < sizeof(bufs) / sizeof(bufs[0]); i++) free(bufs[i]);
  mj_deleteData(W->d);
}

static double now(clockid_t c) {
  struct timespec ts;
  clock_gettime(c, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static void quiet_warning(const char* msg) { (void)msg; } /* counted in d->warning */

static int die(const char* msg) {
  fprintf(stderr, "ppcr_loop: %s\n", msg);
  return 2;
}

int main(int argc, char** argv) {
  if (argc < 8 || argc > 10)
    return die("usage: ppcr_loop MODEL SITE N_STEPS PARAMS OUT FEEDFORWARD THREADS "
               "[N_TRAJ [REPEATS]]");
  const char *model_path = argv[1], *site = argv[2], *params_path = argv[4];
  const char* out_path = argv[5];
  int n_steps = atoi(argv[3]), threads = atoi(argv[7]);
  int n_traj = argc > 8 ? atoi(argv[8]) : 1, repeats = argc > 9 ? atoi(argv[9]) : 1;
  int full = strcmp(argv[6], "full") == 0;
  if (!full && strcmp(argv[6], "gravity") != 0)
    return die("FEEDFORWARD must be full or gravity");
  if (n_steps < 1 || threads < 1 || n_traj < 0 || repeats < 1)
    return die("N_STEPS, THREADS, REPEATS must be >= 1 and N_TRAJ >= 0");
  mju_user_warning = quiet_warning;

  char err[1000] = "";
  size_t len = strlen(model_path);
  mjModel* m = len > 4 && strcmp(model_path + len - 4, ".mjb") == 0
                   ? mj_loadModel(model_path, NULL)
                   : mj_loadXML(model_path, NULL, err, sizeof(err));
  if (!m) {
    fprintf(stderr, "ppcr_loop: cannot load %s: %s\n", model_path, err);
    return 2;
  }
  int sid = mj_name2id(m, mjOBJ_SITE, site);
  if (sid < 0) return die("site not found in the model");
  if (m->nq != m->nv || m->nu != m->nv) return die("needs nq = nv = nu (hinge arm, one motor each)");

  /* the parameter records */
  FILE* f = fopen(params_path, "rb");
  if (!f) return die("cannot open PARAMS");
  double hdr[8];
  if (fread(hdr, sizeof(double), 8, f) != 8 || hdr[0] != PARAMS_MAGIC || hdr[1] != PARAMS_VERSION)
    return die("PARAMS: bad header (not written by build.py of this version?)");
  int n_rollouts = (int)hdr[2], rec = (int)hdr[5];
  if ((int)hdr[3] != m->nq || (int)hdr[4] != m->nv || rec != record_len(m->nq, m->nv))
    return die("PARAMS: nq, nv or record length do not match the model");
  double* records = malloc(sizeof(double) * (size_t)n_rollouts * rec);
  if (fread(records, sizeof(double) * rec, n_rollouts, f) != (size_t)n_rollouts)
    return die("PARAMS: file too short");
  fclose(f);

  if (n_traj > n_rollouts) n_traj = n_rollouts;
  if (threads > n_rollouts) threads = n_rollouts;
  Job job = {.m = m,
             .sid = sid,
             .bid = m->site_bodyid[sid],
             .nq = m->nq,
             .nv = m->nv,
             .n_steps = n_steps,
             .full = full,
             .n_rollouts = n_rollouts,
             .n_traj = n_traj,
             .rec = rec,
             .records = records,
             .results = calloc(n_rollouts, sizeof(Result)),
             .traj = calloc((size_t)n_traj * n_steps * 3 + 1, sizeof(double))};
  Worker* workers = calloc(threads, sizeof(Worker));
  pthread_t* tids = calloc(threads, sizeof(pthread_t));
  for (int k = 0; k < threads; k++) {
    workers[k].job = &job;
    work_init(&workers[k].work, &job);
  }

  /* the timed part: the stepping loop of all rollouts, nothing else */
  double best = INFINITY, cpu_total = 0.0;
  double* walls = calloc(repeats, sizeof(double));
  for (int r = 0; r < repeats; r++) {
    atomic_store(&job.next, 0);
    double c0 = now(CLOCK_PROCESS_CPUTIME_ID), t0 = now(CLOCK_MONOTONIC);
    for (int k = 0; k < threads; k++) pthread_create(&tids[k], NULL, worker_main, &workers[k]);
    for (int k = 0; k < threads; k++) pthread_join(tids[k], NULL);
    walls[r] = now(CLOCK_MONOTONIC) - t0;
    cpu_total += now(CLOCK_PROCESS_CPUTIME_ID) - c0;
    if (walls[r] < best) best = walls[r];
  }

  FILE* o = fopen(out_path, "wb");
  if (!o) return die("cannot write OUT");
  double ohdr[8] = {OUT_MAGIC, n_rollouts, n_steps, n_traj, NRES, best, 0, 0};
  fwrite(ohdr, sizeof(double), 8, o);
  fwrite(job.results, sizeof(Result), n_rollouts, o);
  fwrite(job.traj, sizeof(double), (size_t)n_traj * n_steps * 3, o);
  fclose(o);

  double steps = (double)n_rollouts * n_steps;
  printf("{\"wall_s\": %.9g, \"wall_s_all\": [", best);
  for (int r = 0; r < repeats; r++) printf("%s%.9g", r ? ", " : "", walls[r]);
  printf("], \"cpu_s\": %.9g, \"threads\": %d, \"n_rollouts\": %d, \"n_steps\": %d, "
         "\"env_steps_per_s\": %.9g, \"env_steps_per_cpu_s\": %.9g, \"timestep\": %.17g}\n",
         cpu_total, threads, n_rollouts, n_steps, steps / best, steps * repeats / cpu_total,
         m->opt.timestep);

  for (int k = 0; k < threads; k++) work_free(&workers[k].work);
  free(workers);
  free(tids);
  free(walls);
  free(job.results);
  free(job.traj);
  free(records);
  mj_deleteModel(m);
  return 0;
}
