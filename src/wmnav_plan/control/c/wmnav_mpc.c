/* See wmnav_mpc.h. Compiled together with the generated wmnav_mpc_nlp.c. */
#include <math.h>
#include <stdlib.h>

#include "wmnav_mpc.h"
#include "wmnav_mpc_nlp.h"

struct wmnav_mpc {
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
  int mem;
};

/* One reference to the generated solver that is never given back. When its reference count
 * falls to zero, CasADi's generated code resets its memory-slot counter but keeps the released
 * slots on its free stack, so later instances were handed the same slot twice: two instances
 * solving at once on two threads (the solve runs without Python's GIL) then shared one
 * solver memory (wrong solutions, then heap corruption). With the count never at zero the
 * slots are only ever reused from the free stack. Callers serialise new/free (one lock). */
static int pinned = 0;

wmnav_mpc *wmnav_mpc_new(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  wmnav_mpc *s;
  if (!pinned) {
    wmnav_mpc_nlp_incref();
    pinned = 1;
  }
  if (wmnav_mpc_nlp_work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return NULL;
  s = (wmnav_mpc *)calloc(1, sizeof *s);
  if (!s) return NULL;
  s->arg = (const casadi_real **)calloc((size_t)(sz_arg > 8 ? sz_arg : 8), sizeof *s->arg);
  s->res = (casadi_real **)calloc((size_t)(sz_res > 6 ? sz_res : 6), sizeof *s->res);
  s->iw = (casadi_int *)calloc((size_t)(sz_iw > 1 ? sz_iw : 1), sizeof *s->iw);
  s->w = (casadi_real *)calloc((size_t)(sz_w > 1 ? sz_w : 1), sizeof *s->w);
  wmnav_mpc_nlp_incref();
  s->mem = wmnav_mpc_nlp_checkout();
  if (!s->arg || !s->res || !s->iw || !s->w || s->mem < 0) {
    wmnav_mpc_free(s);
    return NULL;
  }
  return s;
}

int wmnav_mpc_solve(wmnav_mpc *s, const double *const *in, double *const *out) {
  int i;
  for (i = 0; i < 8; ++i) s->arg[i] = in[i];
  for (i = 0; i < 6; ++i) s->res[i] = out[i];
  return wmnav_mpc_nlp(s->arg, s->res, s->iw, s->w, s->mem);
}

void wmnav_mpc_free(wmnav_mpc *s) {
  if (!s) return;
  if (s->mem >= 0) wmnav_mpc_nlp_release(s->mem);
  wmnav_mpc_nlp_decref();
  free((void *)s->arg);
  free(s->res);
  free(s->iw);
  free(s->w);
  free(s);
}

int wmnav_mpc_size(int which) {
  /* sparsity patterns start with (nrow, ncol): inputs 0 (x0), 4 (lbg), 1 (p) */
  static const int input_of[3] = {0, 4, 1};
  if (which < 0 || which > 2) return -1;
  return (int)wmnav_mpc_nlp_sparsity_in(input_of[which])[0];
}

double wmnav_mpc_violation(const double *x, const double *g, const double *lbx, const double *ubx,
                           const double *lbg, const double *ubg) {
  int i, nx = wmnav_mpc_size(0), ng = wmnav_mpc_size(1);
  double worst = 0.0, d;
  for (i = 0; i < nx; ++i) {
    if (!isfinite(x[i])) return INFINITY;
    d = fmax(lbx[i] - x[i], x[i] - ubx[i]);
    if (d > worst) worst = d;
  }
  for (i = 0; i < ng; ++i) {
    if (!isfinite(g[i])) return INFINITY;
    d = fmax(lbg[i] - g[i], g[i] - ubg[i]);
    if (d > worst) worst = d;
  }
  return worst;
}
