/* mpc_main: the tracking MPC alone, as on an embedded target (no Python, no CasADi).
 *
 * Closed loop on an exact unicycle: the robot starts at rest, 5 cm off a circular reference
 * (radius 1.5 m at 0.3 m/s), and applies each command for one period. Per tick: fix stage 0
 * to the state, write the reference into p, shift the previous solution and multipliers as
 * the warm start, solve, check the residuals (the generated solver has no convergence flag),
 * apply (v[1], omega[1]). Prints one line of figures; exit 0 when every solve passed the check
 * and the tracking RMSE is under 5 cm.
 *
 * Build (the files written by wmnav_plan.control.mpc.export_c):
 *   cc -O2 -std=c99 -DCASADI_MAX_NUM_THREADS=4 mpc_main.c wmnav_mpc.c wmnav_mpc_nlp.c -lm -o mpc_main
 * (python -m wmnav_plan.control.export_c OUT_DIR writes them and prints this line)
 * Run: ./mpc_main [ticks]   (default 300) */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wmnav_mpc.h"
#include "wmnav_mpc_problem.h" /* WMNAV_MPC_N, _DT, _V_MAX, _V_REV, _OMEGA_MAX, _ACCEL_MAX, _ALPHA_MAX, _CHECK_TOL */

#define NZ 7
#define RADIUS 1.5
#define SPEED 0.3

static void reference(double t, double *s) {
  double w = SPEED / RADIUS;
  s[0] = RADIUS * sin(w * t);
  s[1] = RADIUS * (1.0 - cos(w * t));
  s[2] = w * t;
  s[3] = SPEED;
  s[4] = w;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e6 * (double)ts.tv_sec + 1e-3 * (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
  const int n = WMNAV_MPC_N;
  const double dt = WMNAV_MPC_DT;
  int ticks = argc > 1 ? atoi(argv[1]) : 300;
  int nx = wmnav_mpc_size(0), ng = wmnav_mpc_size(1), np = wmnav_mpc_size(2);
  int k, i, rejected = 0;
  double *w0, *p, *lbx, *ubx, *lbg, *ubg, *lx0, *lg0, *x, *f, *g, *lx, *lg;
  double *solve_us, state[5] = {0.0, 0.05, 0.0, 0.0, 0.0}, ref[5], sq_err = 0.0, worst = 0.0;
  wmnav_mpc *s;
  if (ticks < 1 || nx != NZ * n + 5 || ng != 5 * n || np != 5 * (n + 1)) {
    fprintf(stderr, "mpc_main: bad tick count or sizes (nx %d ng %d np %d for N %d)\n", nx, ng, np, n);
    return 2;
  }
  s = wmnav_mpc_new();
  w0 = calloc((size_t)nx, sizeof *w0); p = calloc((size_t)np, sizeof *p);
  lbx = calloc((size_t)nx, sizeof *lbx); ubx = calloc((size_t)nx, sizeof *ubx);
  lbg = calloc((size_t)ng, sizeof *lbg); ubg = calloc((size_t)ng, sizeof *ubg);
  lx0 = calloc((size_t)nx, sizeof *lx0); lg0 = calloc((size_t)ng, sizeof *lg0);
  x = calloc((size_t)nx, sizeof *x); f = calloc(1, sizeof *f); g = calloc((size_t)ng, sizeof *g);
  lx = calloc((size_t)nx, sizeof *lx); lg = calloc((size_t)ng, sizeof *lg);
  solve_us = calloc((size_t)ticks, sizeof *solve_us);
  if (!s || !w0 || !p || !lbx || !ubx || !lbg || !ubg || !lx0 || !lg0 || !x || !f || !g || !lx || !lg || !solve_us) {
    fprintf(stderr, "mpc_main: out of memory\n");
    return 2;
  }
  for (i = 0; i < nx; ++i) { lbx[i] = -INFINITY; ubx[i] = INFINITY; }
  for (k = 1; k <= n; ++k) {
    lbx[NZ * k + 3] = -WMNAV_MPC_V_REV; ubx[NZ * k + 3] = WMNAV_MPC_V_MAX;
    lbx[NZ * k + 4] = -WMNAV_MPC_OMEGA_MAX; ubx[NZ * k + 4] = WMNAV_MPC_OMEGA_MAX;
  }
  for (k = 0; k < n; ++k) {
    lbx[NZ * k + 5] = -WMNAV_MPC_ACCEL_MAX; ubx[NZ * k + 5] = WMNAV_MPC_ACCEL_MAX;
    lbx[NZ * k + 6] = -WMNAV_MPC_ALPHA_MAX; ubx[NZ * k + 6] = WMNAV_MPC_ALPHA_MAX;
  }
  /* first guess: the reference (controls zero) */
  for (k = 0; k <= n; ++k) reference(k * dt, w0 + NZ * k);
  for (k = 0; k < ticks; ++k) {
    double t = k * dt, t0, v, om, th;
    const double *in[8];
    double *out[6];
    in[0] = w0; in[1] = p; in[2] = lbx; in[3] = ubx; in[4] = lbg; in[5] = ubg; in[6] = lx0; in[7] = lg0;
    out[0] = x; out[1] = f; out[2] = g; out[3] = lx; out[4] = lg; out[5] = NULL;
    for (i = 0; i < 5; ++i) lbx[i] = ubx[i] = w0[i] = state[i];
    for (i = 0; i <= n; ++i) reference(t + i * dt, p + 5 * i);
    t0 = now_us();
    if (wmnav_mpc_solve(s, in, out)) { fprintf(stderr, "mpc_main: evaluation error\n"); return 1; }
    solve_us[k] = now_us() - t0;
    {
      double viol = wmnav_mpc_violation(x, g, lbx, ubx, lbg, ubg);
      double res = 0.0;
      for (i = 0; i < ng; ++i) res = fmax(res, fabs(g[i]));
      viol = fmax(viol, res);
      if (viol > worst) worst = viol;
      if (!(viol <= WMNAV_MPC_CHECK_TOL)) {
        ++rejected;  /* keep the previous command; the guess below restarts from the reference */
        for (i = 0; i <= n; ++i) reference(t + (i + 1) * dt, w0 + NZ * i);
        memset(lx0, 0, (size_t)nx * sizeof *lx0);
        memset(lg0, 0, (size_t)ng * sizeof *lg0);
        v = state[3]; om = state[4];
        goto apply;
      }
    }
    v = x[NZ + 3];
    om = x[NZ + 4];
    /* warm start for the next tick: everything one stage earlier, the last stage repeated */
    memcpy(w0, x + NZ, (size_t)(nx - NZ) * sizeof *w0);
    memcpy(w0 + nx - 5, x + nx - 5, 5 * sizeof *w0);
    memcpy(lx0, lx + NZ, (size_t)(nx - NZ) * sizeof *lx0);
    memcpy(lx0 + nx - 5, lx + nx - 5, 5 * sizeof *lx0);
    memcpy(lg0, lg + 5, (size_t)(ng - 5) * sizeof *lg0);
    memcpy(lg0 + ng - 5, lg + ng - 5, 5 * sizeof *lg0);
  apply:
    /* the robot: the command held for dt on an exact arc */
    th = state[2];
    if (fabs(om) < 1e-9) {
      state[0] += v * dt * cos(th);
      state[1] += v * dt * sin(th);
    } else {
      state[0] += v / om * (sin(th + om * dt) - sin(th));
      state[1] -= v / om * (cos(th + om * dt) - cos(th));
    }
    state[2] = th + om * dt;
    state[3] = v;
    state[4] = om;
    reference(t + dt, ref);
    sq_err += (state[0] - ref[0]) * (state[0] - ref[0]) + (state[1] - ref[1]) * (state[1] - ref[1]);
  }
  {
    double rmse = sqrt(sq_err / ticks), med, p99;
    qsort(solve_us, (size_t)ticks, sizeof *solve_us, cmp_double);
    med = solve_us[ticks / 2];
    p99 = solve_us[(int)(0.99 * (ticks - 1))];
    printf("mpc_main N=%d ticks=%d solve_us_median=%.1f solve_us_p99=%.1f solve_us_max=%.1f "
           "rejected=%d max_violation=%.3g rmse_m=%.5f\n",
           n, ticks, med, p99, solve_us[ticks - 1], rejected, worst, rmse);
    wmnav_mpc_free(s);
    return (rejected == 0 && rmse < 0.05) ? 0 : 1;
  }
}
