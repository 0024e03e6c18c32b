/* paper_outI_rt.c: see paper_outI_rt.h. Written by casroll 0.1.0
 * (casroll.codegen.standalone); do not edit. */
#include "paper_outI_rt.h"

/* Whether a CasADi sparsity pattern has numel entries, all stored (dense). */
static int dense_of(const casadi_int *sp, casadi_int numel) {
  if (!sp || sp[0] * sp[1] != numel) return 0;
  /* sp[2] == 1: CasADi's compact form of a dense pattern (a column index list starts at
   * 0); else all entries are stored if the last column index is numel */
  return sp[2] == 1 || sp[2 + sp[1]] == numel;
}

int paper_outI_rt_law_init(paper_outI_rt_law_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_outI_law_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_outI_law_SZ_ARG || sz_res > paper_outI_law_SZ_RES ||
      sz_iw > paper_outI_law_SZ_IW || sz_w > paper_outI_law_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_outI_law_n_in() != PAPER_OUTI_LAW_N_IN ||
      paper_outI_law_n_out() != PAPER_OUTI_LAW_N_OUT ||
      !dense_of(paper_outI_law_sparsity_in(PAPER_OUTI_LAW_IN_X), PAPER_OUTI_LAW_IN_X_SIZE) ||
      !dense_of(paper_outI_law_sparsity_in(PAPER_OUTI_LAW_IN_YD), PAPER_OUTI_LAW_IN_YD_SIZE) ||
      !dense_of(paper_outI_law_sparsity_in(PAPER_OUTI_LAW_IN_YD_DOT), PAPER_OUTI_LAW_IN_YD_DOT_SIZE) ||
      !dense_of(paper_outI_law_sparsity_in(PAPER_OUTI_LAW_IN_YD_DDOT), PAPER_OUTI_LAW_IN_YD_DDOT_SIZE) ||
      !dense_of(paper_outI_law_sparsity_in(PAPER_OUTI_LAW_IN_PARAMS), PAPER_OUTI_LAW_IN_PARAMS_SIZE) ||
      !dense_of(paper_outI_law_sparsity_out(PAPER_OUTI_LAW_OUT_TAU), PAPER_OUTI_LAW_OUT_TAU_SIZE) ||
      !dense_of(paper_outI_law_sparsity_out(PAPER_OUTI_LAW_OUT_LAMBDA), PAPER_OUTI_LAW_OUT_LAMBDA_SIZE) ||
      !dense_of(paper_outI_law_sparsity_out(PAPER_OUTI_LAW_OUT_CONE_OK), PAPER_OUTI_LAW_OUT_CONE_OK_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_outI_law_incref();
  m->mem = paper_outI_law_checkout();
  if (m->mem < 0) {
    paper_outI_law_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_law(
    paper_outI_rt_law_t *m,
    const casadi_real *x,
    const casadi_real *yd,
    const casadi_real *yd_dot,
    const casadi_real *yd_ddot,
    const casadi_real *params,
    casadi_real *tau,
    casadi_real *lambda,
    casadi_real *cone_ok) {
  m->arg[0] = x;
  m->arg[1] = yd;
  m->arg[2] = yd_dot;
  m->arg[3] = yd_ddot;
  m->arg[4] = params;
  m->res[0] = tau;
  m->res[1] = lambda;
  m->res[2] = cone_ok;
  return paper_outI_law(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_law_free(paper_outI_rt_law_t *m) {
  if (m->mem < 0) return;
  paper_outI_law_release(m->mem);
  paper_outI_law_decref();
  m->mem = -1;
}

int paper_outI_rt_closed_loop_init(paper_outI_rt_closed_loop_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_outI_closed_loop_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_outI_closed_loop_SZ_ARG || sz_res > paper_outI_closed_loop_SZ_RES ||
      sz_iw > paper_outI_closed_loop_SZ_IW || sz_w > paper_outI_closed_loop_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_outI_closed_loop_n_in() != PAPER_OUTI_CLOSED_LOOP_N_IN ||
      paper_outI_closed_loop_n_out() != PAPER_OUTI_CLOSED_LOOP_N_OUT ||
      !dense_of(paper_outI_closed_loop_sparsity_in(PAPER_OUTI_CLOSED_LOOP_IN_X), PAPER_OUTI_CLOSED_LOOP_IN_X_SIZE) ||
      !dense_of(paper_outI_closed_loop_sparsity_in(PAPER_OUTI_CLOSED_LOOP_IN_YD), PAPER_OUTI_CLOSED_LOOP_IN_YD_SIZE) ||
      !dense_of(paper_outI_closed_loop_sparsity_in(PAPER_OUTI_CLOSED_LOOP_IN_YD_DOT), PAPER_OUTI_CLOSED_LOOP_IN_YD_DOT_SIZE) ||
      !dense_of(paper_outI_closed_loop_sparsity_in(PAPER_OUTI_CLOSED_LOOP_IN_YD_DDOT), PAPER_OUTI_CLOSED_LOOP_IN_YD_DDOT_SIZE) ||
      !dense_of(paper_outI_closed_loop_sparsity_in(PAPER_OUTI_CLOSED_LOOP_IN_PARAMS), PAPER_OUTI_CLOSED_LOOP_IN_PARAMS_SIZE) ||
      !dense_of(paper_outI_closed_loop_sparsity_out(PAPER_OUTI_CLOSED_LOOP_OUT_XDOT), PAPER_OUTI_CLOSED_LOOP_OUT_XDOT_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_outI_closed_loop_incref();
  m->mem = paper_outI_closed_loop_checkout();
  if (m->mem < 0) {
    paper_outI_closed_loop_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_closed_loop(
    paper_outI_rt_closed_loop_t *m,
    const casadi_real *x,
    const casadi_real *yd,
    const casadi_real *yd_dot,
    const casadi_real *yd_ddot,
    const casadi_real *params,
    casadi_real *xdot) {
  m->arg[0] = x;
  m->arg[1] = yd;
  m->arg[2] = yd_dot;
  m->arg[3] = yd_ddot;
  m->arg[4] = params;
  m->res[0] = xdot;
  return paper_outI_closed_loop(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_closed_loop_free(paper_outI_rt_closed_loop_t *m) {
  if (m->mem < 0) return;
  paper_outI_closed_loop_release(m->mem);
  paper_outI_closed_loop_decref();
  m->mem = -1;
}

int paper_outI_rt_rk4_step_init(paper_outI_rt_rk4_step_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_outI_rk4_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_outI_rk4_step_SZ_ARG || sz_res > paper_outI_rk4_step_SZ_RES ||
      sz_iw > paper_outI_rk4_step_SZ_IW || sz_w > paper_outI_rk4_step_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_outI_rk4_step_n_in() != PAPER_OUTI_RK4_STEP_N_IN ||
      paper_outI_rk4_step_n_out() != PAPER_OUTI_RK4_STEP_N_OUT ||
      !dense_of(paper_outI_rk4_step_sparsity_in(PAPER_OUTI_RK4_STEP_IN_X), PAPER_OUTI_RK4_STEP_IN_X_SIZE) ||
      !dense_of(paper_outI_rk4_step_sparsity_in(PAPER_OUTI_RK4_STEP_IN_R0), PAPER_OUTI_RK4_STEP_IN_R0_SIZE) ||
      !dense_of(paper_outI_rk4_step_sparsity_in(PAPER_OUTI_RK4_STEP_IN_R1), PAPER_OUTI_RK4_STEP_IN_R1_SIZE) ||
      !dense_of(paper_outI_rk4_step_sparsity_in(PAPER_OUTI_RK4_STEP_IN_R2), PAPER_OUTI_RK4_STEP_IN_R2_SIZE) ||
      !dense_of(paper_outI_rk4_step_sparsity_in(PAPER_OUTI_RK4_STEP_IN_PARAMS), PAPER_OUTI_RK4_STEP_IN_PARAMS_SIZE) ||
      !dense_of(paper_outI_rk4_step_sparsity_out(PAPER_OUTI_RK4_STEP_OUT_X_NEXT), PAPER_OUTI_RK4_STEP_OUT_X_NEXT_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_outI_rk4_step_incref();
  m->mem = paper_outI_rk4_step_checkout();
  if (m->mem < 0) {
    paper_outI_rk4_step_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_rk4_step(
    paper_outI_rt_rk4_step_t *m,
    const casadi_real *x,
    const casadi_real *r0,
    const casadi_real *r1,
    const casadi_real *r2,
    const casadi_real *params,
    casadi_real *x_next) {
  m->arg[0] = x;
  m->arg[1] = r0;
  m->arg[2] = r1;
  m->arg[3] = r2;
  m->arg[4] = params;
  m->res[0] = x_next;
  return paper_outI_rk4_step(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_rk4_step_free(paper_outI_rt_rk4_step_t *m) {
  if (m->mem < 0) return;
  paper_outI_rk4_step_release(m->mem);
  paper_outI_rk4_step_decref();
  m->mem = -1;
}

int paper_outI_rt_f_init(paper_outI_rt_f_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_f_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_f_SZ_ARG || sz_res > paper_f_SZ_RES ||
      sz_iw > paper_f_SZ_IW || sz_w > paper_f_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_f_n_in() != PAPER_OUTI_F_N_IN ||
      paper_f_n_out() != PAPER_OUTI_F_N_OUT ||
      !dense_of(paper_f_sparsity_in(PAPER_OUTI_F_IN_X), PAPER_OUTI_F_IN_X_SIZE) ||
      !dense_of(paper_f_sparsity_out(PAPER_OUTI_F_OUT_F), PAPER_OUTI_F_OUT_F_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_f_incref();
  m->mem = paper_f_checkout();
  if (m->mem < 0) {
    paper_f_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_f(
    paper_outI_rt_f_t *m,
    const casadi_real *x,
    casadi_real *f) {
  m->arg[0] = x;
  m->res[0] = f;
  return paper_f(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_f_free(paper_outI_rt_f_t *m) {
  if (m->mem < 0) return;
  paper_f_release(m->mem);
  paper_f_decref();
  m->mem = -1;
}

int paper_outI_rt_g_init(paper_outI_rt_g_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_g_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_g_SZ_ARG || sz_res > paper_g_SZ_RES ||
      sz_iw > paper_g_SZ_IW || sz_w > paper_g_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_g_n_in() != PAPER_OUTI_G_N_IN ||
      paper_g_n_out() != PAPER_OUTI_G_N_OUT ||
      !dense_of(paper_g_sparsity_in(PAPER_OUTI_G_IN_X), PAPER_OUTI_G_IN_X_SIZE) ||
      !dense_of(paper_g_sparsity_out(PAPER_OUTI_G_OUT_G), PAPER_OUTI_G_OUT_G_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_g_incref();
  m->mem = paper_g_checkout();
  if (m->mem < 0) {
    paper_g_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_g(
    paper_outI_rt_g_t *m,
    const casadi_real *x,
    casadi_real *g) {
  m->arg[0] = x;
  m->res[0] = g;
  return paper_g(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_g_free(paper_outI_rt_g_t *m) {
  if (m->mem < 0) return;
  paper_g_release(m->mem);
  paper_g_decref();
  m->mem = -1;
}

int paper_outI_rt_contact_forces_init(paper_outI_rt_contact_forces_t *m) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  m->mem = -1;
  if (paper_contact_forces_work(&sz_arg, &sz_res, &sz_iw, &sz_w) ||
      sz_arg > paper_contact_forces_SZ_ARG || sz_res > paper_contact_forces_SZ_RES ||
      sz_iw > paper_contact_forces_SZ_IW || sz_w > paper_contact_forces_SZ_W)
    return PAPER_OUTI_RT_ERR_SIZES;
  if (paper_contact_forces_n_in() != PAPER_OUTI_CONTACT_FORCES_N_IN ||
      paper_contact_forces_n_out() != PAPER_OUTI_CONTACT_FORCES_N_OUT ||
      !dense_of(paper_contact_forces_sparsity_in(PAPER_OUTI_CONTACT_FORCES_IN_X), PAPER_OUTI_CONTACT_FORCES_IN_X_SIZE) ||
      !dense_of(paper_contact_forces_sparsity_in(PAPER_OUTI_CONTACT_FORCES_IN_TAU), PAPER_OUTI_CONTACT_FORCES_IN_TAU_SIZE) ||
      !dense_of(paper_contact_forces_sparsity_out(PAPER_OUTI_CONTACT_FORCES_OUT_LAMBDA), PAPER_OUTI_CONTACT_FORCES_OUT_LAMBDA_SIZE) ||
      !dense_of(paper_contact_forces_sparsity_out(PAPER_OUTI_CONTACT_FORCES_OUT_QDD), PAPER_OUTI_CONTACT_FORCES_OUT_QDD_SIZE))
    return PAPER_OUTI_RT_ERR_SIZES;
  paper_contact_forces_incref();
  m->mem = paper_contact_forces_checkout();
  if (m->mem < 0) {
    paper_contact_forces_decref();
    return PAPER_OUTI_RT_ERR_MEMORY;
  }
  return PAPER_OUTI_RT_OK;
}

int paper_outI_rt_contact_forces(
    paper_outI_rt_contact_forces_t *m,
    const casadi_real *x,
    const casadi_real *tau,
    casadi_real *lambda,
    casadi_real *qdd) {
  m->arg[0] = x;
  m->arg[1] = tau;
  m->res[0] = lambda;
  m->res[1] = qdd;
  return paper_contact_forces(m->arg, m->res, m->iw, m->w, m->mem);
}

void paper_outI_rt_contact_forces_free(paper_outI_rt_contact_forces_t *m) {
  if (m->mem < 0) return;
  paper_contact_forces_release(m->mem);
  paper_contact_forces_decref();
  m->mem = -1;
}
