/* A closed loop of the two-arm rolling controller in plain C, on the generated code.
 *
 *   controller_demo INPUT.txt
 *
 * INPUT.txt (written by casroll.codegen.example_input, e.g. centering.txt): the initial
 * state x0 (38), the law's parameters (23: Kp, Kd, fn_min, mu, cone_margin), the step
 * dt [s] the code was generated for,
 * and a quintic reference (per output: start goal t0 t1). The program
 *   1. evaluates the control law at x0 with the reference at t = 0,
 *   2. runs the whole closed loop (N RK4 steps, N fixed at generation) with one call of
 *      paper_outI_rollout, then again step by step with paper_outI_rk4_step (what a
 *      real-time loop does), and compares the two,
 * and prints the results (%.17g) and timings, one "key: values" line each.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "example_io.h"
#include "paper_outI_control.h"

static double wall(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Work arrays of a generated function (sizes from its _work entry point). */
typedef struct {
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
} work_t;

static work_t work(int (*sizes)(casadi_int *, casadi_int *, casadi_int *, casadi_int *)) {
  casadi_int na, nr, niw, nw;
  work_t m;
  sizes(&na, &nr, &niw, &nw);
  m.arg = calloc((size_t)na + 1, sizeof *m.arg);
  m.res = calloc((size_t)nr + 1, sizeof *m.res);
  m.iw = calloc((size_t)niw + 1, sizeof *m.iw);
  m.w = calloc((size_t)nw + 1, sizeof *m.w);
  return m;
}

static void print(const char *key, const double *v, int n) {
  printf("%s:", key);
  for (int i = 0; i < n; ++i) printf(" %.17g", v[i]);
  printf("\n");
}

int main(int argc, char **argv) {
  example_input_t in;
  double r[NR];
  if (argc != 2) {
    fprintf(stderr, "usage: %s INPUT.txt (see casroll.codegen.example_input)\n", argv[0]);
    return 2;
  }
  if (read_input(argv[1], &in)) {
    fprintf(stderr, "%s: unreadable, or not %d numbers (x0, params, dt, 10 x [start goal t0 t1])\n",
            argv[1], NIN);
    return 2;
  }
  const double *x0 = in.x0, *p = in.p, dt = in.dt;

  /* 1. The control law at x0, t = 0. */
  double tau[12], lam[8], ok;
  work_t m = work(paper_outI_law_work);
  reference(in.q, 0.0, r);
  m.arg[0] = x0, m.arg[1] = r, m.arg[2] = r + NY, m.arg[3] = r + 2 * NY, m.arg[4] = p;
  m.res[0] = tau, m.res[1] = lam, m.res[2] = &ok;
  if (paper_outI_law(m.arg, m.res, m.iw, m.w, 0)) return 1;
  print("law_tau", tau, 12);
  print("law_lambda", lam, 8);
  print("law_cone_ok", &ok, 1);

  /* 2. The closed loop: N steps in one call of the rollout. */
  const int N = (int)paper_outI_rollout_sparsity_in(1)[1];
  double *R = malloc(sizeof(double) * 3 * NR * (size_t)N);
  double *X = malloc(sizeof(double) * NX * (size_t)N);
  double *R0 = R, *R1 = R + NR * N, *R2 = R + 2 * NR * N;
  for (int k = 0; k < N; ++k) {
    double t = k * dt;
    reference(in.q, t, R0 + NR * k);
    reference(in.q, t + dt / 2, R1 + NR * k);
    reference(in.q, t + dt, R2 + NR * k);
  }
  work_t mr = work(paper_outI_rollout_work);
  mr.arg[0] = x0, mr.arg[1] = R0, mr.arg[2] = R1, mr.arg[3] = R2, mr.arg[4] = p;
  mr.res[0] = X;
  double tic = wall();
  if (paper_outI_rollout(mr.arg, mr.res, mr.iw, mr.w, 0)) return 1;
  double t_roll = wall() - tic;

  /* 3. The same, step by step. */
  double x[NX], xn[NX], diff = 0;
  work_t ms = work(paper_outI_rk4_step_work);
  for (int i = 0; i < NX; ++i) x[i] = x0[i];
  tic = wall();
  for (int k = 0; k < N; ++k) {
    ms.arg[0] = x, ms.arg[1] = R0 + NR * k, ms.arg[2] = R1 + NR * k;
    ms.arg[3] = R2 + NR * k, ms.arg[4] = p, ms.res[0] = xn;
    if (paper_outI_rk4_step(ms.arg, ms.res, ms.iw, ms.w, 0)) return 1;
    for (int i = 0; i < NX; ++i) {
      x[i] = xn[i];
      diff = fmax(diff, fabs(x[i] - X[NX * k + i]));
    }
  }
  double t_step = wall() - tic;

  double steps = N, T = N * dt;
  print("steps", &steps, 1);
  print("final_state", X + NX * (N - 1), NX);
  print("max_abs_diff_step_vs_rollout", &diff, 1);
  printf("rollout_wall_s: %.6f (real-time factor %.0f)\n", t_roll, T / t_roll);
  printf("step_loop_wall_s: %.6f (real-time factor %.0f)\n", t_step, T / t_step);
  return 0;
}
