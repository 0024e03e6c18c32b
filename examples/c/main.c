/* A closed loop of the two-arm rolling controller in plain C, on the generated code.
 *
 *   controller_demo INPUT.txt
 *
 * INPUT.txt (written by casroll.codegen.example_input, e.g. centering.txt): the initial
 * state x0, the law's parameters (Kp, Kd, fn_min, mu, cone_margin), the step dt [s] the
 * code was generated for, and a quintic reference (per output: start goal t0 t1). The
 * program
 *   1. evaluates the control law at x0 with the reference at t = 0,
 *   2. runs the whole continuous closed loop (PAPER_OUTI_ROLLOUT_STEPS RK4 steps) with one
 *      call of paper_outI_rollout (the CasADi C API: arg/res arrays, work from _work),
 *      then again step by step with the allocation-free wrapper of paper_outI_rk4_step,
 *      and compares the two,
 * and prints the results (%.17g) and timings, one "key: values" line each. The
 * fixed-rate loop of a real controller (sampled data, torques held): rt_loop.c.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "example_io.h"
#include "paper_outI_rt.h"

static double wall(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Work arrays of a generated function for the CasADi C API (sizes from its _work). */
typedef struct {
  const casadi_real **arg;
  casadi_real **res;
  casadi_int *iw;
  casadi_real *w;
} work_t;

static int work(int (*sizes)(casadi_int *, casadi_int *, casadi_int *, casadi_int *),
                work_t *m) {
  casadi_int na, nr, niw, nw;
  if (sizes(&na, &nr, &niw, &nw)) return -1;
  m->arg = calloc((size_t)na + 1, sizeof *m->arg);
  m->res = calloc((size_t)nr + 1, sizeof *m->res);
  m->iw = calloc((size_t)niw + 1, sizeof *m->iw);
  m->w = calloc((size_t)nw + 1, sizeof *m->w);
  return m->arg && m->res && m->iw && m->w ? 0 : -1;
}

int main(int argc, char **argv) {
  static paper_outI_rt_law_t law; /* fixed-size work memory: static, not on the stack */
  static paper_outI_rt_rk4_step_t step;
  example_input_t in;
  double r[NR];
  if (argc != 2) {
    fprintf(stderr, "usage: %s INPUT.txt (see casroll.codegen.example_input)\n", argv[0]);
    return 2;
  }
  if (read_input(argv[1], &in)) {
    fprintf(stderr, "%s: unreadable, or not %d numbers (x0, params, dt, %d x [start goal t0 t1])\n",
            argv[1], NIN, NY);
    return 2;
  }
  if (paper_outI_rt_law_init(&law) || paper_outI_rt_rk4_step_init(&step)) {
    fprintf(stderr, "the generated headers and code do not match: rebuild from one folder\n");
    return 1;
  }
  const double *x0 = in.x0, *p = in.p, dt = in.dt;

  /* 1. The control law at x0, t = 0. */
  double tau[NTAU], lam[NLAM], ok;
  reference(&in, 0.0, r);
  if (paper_outI_rt_law(&law, x0, r + PAPER_OUTI_REF_YD_OFFSET, r + PAPER_OUTI_REF_YD_DOT_OFFSET,
                        r + PAPER_OUTI_REF_YD_DDOT_OFFSET, p, tau, lam, &ok))
    return 1;
  print_vector("law_tau", tau, NTAU);
  print_vector("law_lambda", lam, NLAM);
  print_vector("law_cone_ok", &ok, 1);

  /* 2. The closed loop: N steps in one call of the rollout (an offline computation: its
   * work memory, megabytes, is allocated here). Column k of R0, R1, R2 is the reference
   * at t_k, t_k + dt/2, t_k + dt; column k of X the state after step k. */
  const int N = PAPER_OUTI_ROLLOUT_STEPS;
  double *R = malloc(sizeof(double) * 3 * NR * (size_t)N);
  double *X = malloc(sizeof(double) * NX * (size_t)N);
  work_t mr;
  if (!R || !X || work(paper_outI_rollout_work, &mr)) return 1;
  double *R0 = R, *R1 = R + NR * N, *R2 = R + 2 * NR * N;
  for (int k = 0; k < N; ++k) {
    double t = k * dt;
    reference(&in, t, R0 + NR * k);
    reference(&in, t + dt / 2, R1 + NR * k);
    reference(&in, t + dt, R2 + NR * k);
  }
  mr.arg[PAPER_OUTI_ROLLOUT_IN_X0] = x0;
  mr.arg[PAPER_OUTI_ROLLOUT_IN_R0] = R0;
  mr.arg[PAPER_OUTI_ROLLOUT_IN_R1] = R1;
  mr.arg[PAPER_OUTI_ROLLOUT_IN_R2] = R2;
  mr.arg[PAPER_OUTI_ROLLOUT_IN_PARAMS] = p;
  mr.res[PAPER_OUTI_ROLLOUT_OUT_X] = X;
  double tic = wall();
  if (paper_outI_rollout(mr.arg, mr.res, mr.iw, mr.w, 0)) return 1;
  double t_roll = wall() - tic;

  /* 3. The same, step by step (the fixed-size wrapper: no allocation per step). */
  double x[NX], xn[NX], diff = 0;
  for (int i = 0; i < NX; ++i) x[i] = x0[i];
  tic = wall();
  for (int k = 0; k < N; ++k) {
    if (paper_outI_rt_rk4_step(&step, x, R0 + NR * k, R1 + NR * k, R2 + NR * k, p, xn)) return 1;
    for (int i = 0; i < NX; ++i) {
      x[i] = xn[i];
      diff = fmax(diff, fabs(x[i] - X[NX * k + i]));
    }
  }
  double t_step = wall() - tic;

  double steps = N, T = N * dt;
  print_vector("steps", &steps, 1);
  print_vector("final_state", X + NX * (N - 1), NX);
  print_vector("max_abs_diff_step_vs_rollout", &diff, 1);
  printf("final_object_height_m: %.17g\n", X[NX * (N - 1) + PAPER_OUTI_X_Z2]);
  printf("rollout_wall_s: %.6f (real-time factor %.0f)\n", t_roll, T / t_roll);
  printf("step_loop_wall_s: %.6f (real-time factor %.0f)\n", t_step, T / t_step);
  paper_outI_rt_law_free(&law);
  paper_outI_rt_rk4_step_free(&step);
  free(R), free(X), free(mr.arg), free(mr.res), free(mr.iw), free(mr.w);
  return 0;
}
