/* paper_outI_rt.h: allocation-free calls of paper_outI's generated functions.
 *
 * Written by casroll 0.1.0 (casroll.codegen.standalone); do not edit: regenerate
 * with
 *   python3 -m casroll.codegen --no-compile   (the default model)
 *   casroll codegen --out DIR                 (a configured model)
 *
 * Each function F below has a work struct of fixed size (paper_outI_rt_F_t: the argument
 * pointers and the work arrays CasADi sized at generation, F_SZ_ARG ... F_SZ_W), so a
 * control loop needs no malloc, ever. The pattern:
 *
 *   static paper_outI_rt_law_t m;                 static storage (or allocated once)
 *   if (paper_outI_rt_law_init(&m)) abort();      once, before the loop
 *   for (;;) {                                    at the control rate
 *     ... read the inputs ...
 *     if (paper_outI_rt_law(&m, ...inputs..., ...outputs...)) ...;  (0: success)
 *     ... write the outputs ...
 *   }
 *   paper_outI_rt_law_free(&m);
 *
 * A call is the generated straight-line code: no allocation, no system call, no lock, no
 * I/O; its time is bounded (the law's only branch is the least-bad-squeeze fallback, a
 * fixed 40-step search that runs only when no squeeze fits both friction cones, reported
 * by cone_ok = 0). Arrays are plain dense casadi_real (double) vectors, matrices
 * column-major; sizes and indices: paper_outI_layout.h. An input pointer may be NULL (read
 * as zeros), an output pointer NULL (not written). A struct serves one caller at a time:
 * use one per thread.
 *
 * _init returns PAPER_OUTI_RT_OK (0), PAPER_OUTI_RT_ERR_SIZES (the headers and the compiled
 * code are of different generations: build everything from one generated folder) or
 * PAPER_OUTI_RT_ERR_MEMORY. A call returns the generated code's status (0: success).
 */
#ifndef PAPER_OUTI_RT_H
#define PAPER_OUTI_RT_H

#include "paper_outI_control.h"
#include "paper_outI_dynamics.h"
#include "paper_outI_forces.h"
#include "paper_outI_layout.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PAPER_OUTI_RT_OK 0
#define PAPER_OUTI_RT_ERR_SIZES (-1)
#define PAPER_OUTI_RT_ERR_MEMORY (-2)

/* paper_outI_law: (x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_outI_law_SZ_ARG + 1];
  casadi_real *res[paper_outI_law_SZ_RES + 1];
  casadi_int iw[paper_outI_law_SZ_IW + 1];
  casadi_real w[paper_outI_law_SZ_W + 1];
  int mem;
} paper_outI_rt_law_t;
int paper_outI_rt_law_init(paper_outI_rt_law_t *m);
int paper_outI_rt_law(
    paper_outI_rt_law_t *m,
    const casadi_real *x,
    const casadi_real *yd,
    const casadi_real *yd_dot,
    const casadi_real *yd_ddot,
    const casadi_real *params,
    casadi_real *tau,
    casadi_real *lambda,
    casadi_real *cone_ok);
void paper_outI_rt_law_free(paper_outI_rt_law_t *m);

/* paper_outI_closed_loop: (x, yd, yd_dot, yd_ddot, params) -> (xdot) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_outI_closed_loop_SZ_ARG + 1];
  casadi_real *res[paper_outI_closed_loop_SZ_RES + 1];
  casadi_int iw[paper_outI_closed_loop_SZ_IW + 1];
  casadi_real w[paper_outI_closed_loop_SZ_W + 1];
  int mem;
} paper_outI_rt_closed_loop_t;
int paper_outI_rt_closed_loop_init(paper_outI_rt_closed_loop_t *m);
int paper_outI_rt_closed_loop(
    paper_outI_rt_closed_loop_t *m,
    const casadi_real *x,
    const casadi_real *yd,
    const casadi_real *yd_dot,
    const casadi_real *yd_ddot,
    const casadi_real *params,
    casadi_real *xdot);
void paper_outI_rt_closed_loop_free(paper_outI_rt_closed_loop_t *m);

/* paper_outI_rk4_step: (x, r0, r1, r2, params) -> (x_next) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_outI_rk4_step_SZ_ARG + 1];
  casadi_real *res[paper_outI_rk4_step_SZ_RES + 1];
  casadi_int iw[paper_outI_rk4_step_SZ_IW + 1];
  casadi_real w[paper_outI_rk4_step_SZ_W + 1];
  int mem;
} paper_outI_rt_rk4_step_t;
int paper_outI_rt_rk4_step_init(paper_outI_rt_rk4_step_t *m);
int paper_outI_rt_rk4_step(
    paper_outI_rt_rk4_step_t *m,
    const casadi_real *x,
    const casadi_real *r0,
    const casadi_real *r1,
    const casadi_real *r2,
    const casadi_real *params,
    casadi_real *x_next);
void paper_outI_rt_rk4_step_free(paper_outI_rt_rk4_step_t *m);

/* paper_f: (x) -> (f) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_f_SZ_ARG + 1];
  casadi_real *res[paper_f_SZ_RES + 1];
  casadi_int iw[paper_f_SZ_IW + 1];
  casadi_real w[paper_f_SZ_W + 1];
  int mem;
} paper_outI_rt_f_t;
int paper_outI_rt_f_init(paper_outI_rt_f_t *m);
int paper_outI_rt_f(
    paper_outI_rt_f_t *m,
    const casadi_real *x,
    casadi_real *f);
void paper_outI_rt_f_free(paper_outI_rt_f_t *m);

/* paper_g: (x) -> (g) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_g_SZ_ARG + 1];
  casadi_real *res[paper_g_SZ_RES + 1];
  casadi_int iw[paper_g_SZ_IW + 1];
  casadi_real w[paper_g_SZ_W + 1];
  int mem;
} paper_outI_rt_g_t;
int paper_outI_rt_g_init(paper_outI_rt_g_t *m);
int paper_outI_rt_g(
    paper_outI_rt_g_t *m,
    const casadi_real *x,
    casadi_real *g);
void paper_outI_rt_g_free(paper_outI_rt_g_t *m);

/* paper_contact_forces: (x, tau) -> (lambda, qdd) */
typedef struct {
  /* sizes + 1: C99 has no zero-length arrays */
  const casadi_real *arg[paper_contact_forces_SZ_ARG + 1];
  casadi_real *res[paper_contact_forces_SZ_RES + 1];
  casadi_int iw[paper_contact_forces_SZ_IW + 1];
  casadi_real w[paper_contact_forces_SZ_W + 1];
  int mem;
} paper_outI_rt_contact_forces_t;
int paper_outI_rt_contact_forces_init(paper_outI_rt_contact_forces_t *m);
int paper_outI_rt_contact_forces(
    paper_outI_rt_contact_forces_t *m,
    const casadi_real *x,
    const casadi_real *tau,
    casadi_real *lambda,
    casadi_real *qdd);
void paper_outI_rt_contact_forces_free(paper_outI_rt_contact_forces_t *m);

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* PAPER_OUTI_RT_H */
