/* paper_outI_layout.h: the sizes and indices of paper_outI's vectors and functions.
 *
 * Written by casroll 0.1.0 (casroll.codegen.standalone) from the model's layout
 * (casroll.model.layout, Tracker.layout in Python); do not edit: regenerate with
 *   python3 -m casroll.codegen --no-compile   (the default model)
 *   casroll codegen --out DIR                 (a configured model)
 * Use these names instead of index literals; they change with the model.
 *
 *   PAPER_OUTI_N<V>                 the size of vector V
 *   PAPER_OUTI_<V>_<ELEMENT>        the index of one element (x[PAPER_OUTI_X_Z2]: the object's z)
 *   PAPER_OUTI_<V>_<BLOCK>_OFFSET   the first index of a named block (x + PAPER_OUTI_X_OBJECT_OFFSET)
 *   PAPER_OUTI_<V>_<BLOCK>_SIZE     its size
 *   PAPER_OUTI_<V>_LABELS           "name [unit]" of every element, a brace initialiser
 *   PAPER_OUTI_<F>_IN_<ARG>         argument positions of generated function F (arg[] / res[]
 *   PAPER_OUTI_<F>_OUT_<RES>        of the CasADi C API), and _SIZE their number of entries
 *
 * V: X the state, Y the outputs (and the references yd, yd_dot, yd_ddot), P the law's
 * parameters, TAU the inputs, LAM the contact forces, REF the RK4 step's stacked
 * reference [yd; yd_dot; yd_ddot]. Element names are casroll's (Python's Layout) in upper
 * case: x2' -> X2_DOT, tau[x1] -> TAU_X1, Kp[z2] -> P_KP_Z2. Matrices are column-major.
 */
#ifndef PAPER_OUTI_LAYOUT_H
#define PAPER_OUTI_LAYOUT_H

/* The model */
#define PAPER_OUTI_DT 0.001  /* step [s] of rk4_step and rollout (the generated dt) */
#define PAPER_OUTI_ROLLOUT_STEPS 3000  /* steps N of one rollout call */

/* the state x = [q; U; nu]: x (38) */
#define PAPER_OUTI_NX 38  /* size of x */
#define PAPER_OUTI_X_X1 0  /* x1 [m] */
#define PAPER_OUTI_X_Y1 1  /* y1 [m] */
#define PAPER_OUTI_X_Z1 2  /* z1 [m] */
#define PAPER_OUTI_X_ROLL1 3  /* roll1 [rad] */
#define PAPER_OUTI_X_PITCH1 4  /* pitch1 [rad] */
#define PAPER_OUTI_X_YAW1 5  /* yaw1 [rad] */
#define PAPER_OUTI_X_X2 6  /* x2 [m] */
#define PAPER_OUTI_X_Y2 7  /* y2 [m] */
#define PAPER_OUTI_X_Z2 8  /* z2 [m] */
#define PAPER_OUTI_X_ROLL2 9  /* roll2 [rad] */
#define PAPER_OUTI_X_PITCH2 10  /* pitch2 [rad] */
#define PAPER_OUTI_X_YAW2 11  /* yaw2 [rad] */
#define PAPER_OUTI_X_X3 12  /* x3 [m] */
#define PAPER_OUTI_X_Y3 13  /* y3 [m] */
#define PAPER_OUTI_X_Z3 14  /* z3 [m] */
#define PAPER_OUTI_X_ROLL3 15  /* roll3 [rad] */
#define PAPER_OUTI_X_PITCH3 16  /* pitch3 [rad] */
#define PAPER_OUTI_X_YAW3 17  /* yaw3 [rad] */
#define PAPER_OUTI_X_U1 18  /* u1 [m] */
#define PAPER_OUTI_X_V1 19  /* v1 [m] */
#define PAPER_OUTI_X_U2 20  /* u2 [rad] */
#define PAPER_OUTI_X_V2 21  /* v2 [rad] */
#define PAPER_OUTI_X_PSI1 22  /* psi1 [rad] */
#define PAPER_OUTI_X_U3 23  /* u3 [m] */
#define PAPER_OUTI_X_V3 24  /* v3 [m] */
#define PAPER_OUTI_X_U4 25  /* u4 [rad] */
#define PAPER_OUTI_X_V4 26  /* v4 [rad] */
#define PAPER_OUTI_X_PSI2 27  /* psi2 [rad] */
#define PAPER_OUTI_X_X2_DOT 28  /* x2' [m/s] */
#define PAPER_OUTI_X_Y2_DOT 29  /* y2' [m/s] */
#define PAPER_OUTI_X_Z2_DOT 30  /* z2' [m/s] */
#define PAPER_OUTI_X_ROLL2_DOT 31  /* roll2' [rad/s] */
#define PAPER_OUTI_X_PITCH2_DOT 32  /* pitch2' [rad/s] */
#define PAPER_OUTI_X_YAW2_DOT 33  /* yaw2' [rad/s] */
#define PAPER_OUTI_X_U1_DOT 34  /* u1' [m/s] */
#define PAPER_OUTI_X_V1_DOT 35  /* v1' [m/s] */
#define PAPER_OUTI_X_U3_DOT 36  /* u3' [m/s] */
#define PAPER_OUTI_X_V3_DOT 37  /* v3' [m/s] */
#define PAPER_OUTI_X_Q_OFFSET 0  /* block q: x[0:18] */
#define PAPER_OUTI_X_Q_SIZE 18
#define PAPER_OUTI_X_ARM1_OFFSET 0  /* block arm1: x[0:6] */
#define PAPER_OUTI_X_ARM1_SIZE 6
#define PAPER_OUTI_X_X2_OFFSET 6  /* block X2: x[6:9] */
#define PAPER_OUTI_X_X2_SIZE 3
#define PAPER_OUTI_X_PHI2_OFFSET 9  /* block Phi2: x[9:12] */
#define PAPER_OUTI_X_PHI2_SIZE 3
#define PAPER_OUTI_X_ARM2_OFFSET 12  /* block arm2: x[12:18] */
#define PAPER_OUTI_X_ARM2_SIZE 6
#define PAPER_OUTI_X_OBJECT_OFFSET 6  /* block object: x[6:12] */
#define PAPER_OUTI_X_OBJECT_SIZE 6
#define PAPER_OUTI_X_U_OFFSET 18  /* block U: x[18:28] */
#define PAPER_OUTI_X_U_SIZE 10
#define PAPER_OUTI_X_U1_OFFSET 18  /* block U1: x[18:20] */
#define PAPER_OUTI_X_U1_SIZE 2
#define PAPER_OUTI_X_U2_OFFSET 20  /* block U2: x[20:22] */
#define PAPER_OUTI_X_U2_SIZE 2
#define PAPER_OUTI_X_PSI1_OFFSET 22  /* block psi1: x[22:23] */
#define PAPER_OUTI_X_PSI1_SIZE 1
#define PAPER_OUTI_X_U3_OFFSET 23  /* block U3: x[23:25] */
#define PAPER_OUTI_X_U3_SIZE 2
#define PAPER_OUTI_X_U4_OFFSET 25  /* block U4: x[25:27] */
#define PAPER_OUTI_X_U4_SIZE 2
#define PAPER_OUTI_X_PSI2_OFFSET 27  /* block psi2: x[27:28] */
#define PAPER_OUTI_X_PSI2_SIZE 1
#define PAPER_OUTI_X_CONTACT1_OFFSET 18  /* block contact1: x[18:23] */
#define PAPER_OUTI_X_CONTACT1_SIZE 5
#define PAPER_OUTI_X_CONTACT2_OFFSET 23  /* block contact2: x[23:28] */
#define PAPER_OUTI_X_CONTACT2_SIZE 5
#define PAPER_OUTI_X_NU_OFFSET 28  /* block nu: x[28:38] */
#define PAPER_OUTI_X_NU_SIZE 10
#define PAPER_OUTI_X_X2D_OFFSET 28  /* block X2d: x[28:31] */
#define PAPER_OUTI_X_X2D_SIZE 3
#define PAPER_OUTI_X_PHI2D_OFFSET 31  /* block Phi2d: x[31:34] */
#define PAPER_OUTI_X_PHI2D_SIZE 3
#define PAPER_OUTI_X_U1D_OFFSET 34  /* block U1d: x[34:36] */
#define PAPER_OUTI_X_U1D_SIZE 2
#define PAPER_OUTI_X_U3D_OFFSET 36  /* block U3d: x[36:38] */
#define PAPER_OUTI_X_U3D_SIZE 2
#define PAPER_OUTI_X_SELF1_OFFSET 38  /* block self1: x[38:38] */
#define PAPER_OUTI_X_SELF1_SIZE 0
#define PAPER_OUTI_X_SELF3_OFFSET 38  /* block self3: x[38:38] */
#define PAPER_OUTI_X_SELF3_SIZE 0
#define PAPER_OUTI_X_OBJECT_D_OFFSET 28  /* block object_d: x[28:34] */
#define PAPER_OUTI_X_OBJECT_D_SIZE 6
#define PAPER_OUTI_X_LABELS {"x1 [m]", "y1 [m]", "z1 [m]", "roll1 [rad]", "pitch1 [rad]", "yaw1 [rad]", "x2 [m]", "y2 [m]", "z2 [m]", "roll2 [rad]", "pitch2 [rad]", "yaw2 [rad]", "x3 [m]", "y3 [m]", "z3 [m]", "roll3 [rad]", "pitch3 [rad]", "yaw3 [rad]", "u1 [m]", "v1 [m]", "u2 [rad]", "v2 [rad]", "psi1 [rad]", "u3 [m]", "v3 [m]", "u4 [rad]", "v4 [rad]", "psi2 [rad]", "x2' [m/s]", "y2' [m/s]", "z2' [m/s]", "roll2' [rad/s]", "pitch2' [rad/s]", "yaw2' [rad/s]", "u1' [m/s]", "v1' [m/s]", "u3' [m/s]", "v3' [m/s]"}  /* initialiser: char const *l[] = ... */

/* the outputs y (also the size of yd, yd_dot, yd_ddot): y (10) */
#define PAPER_OUTI_NY 10  /* size of y */
#define PAPER_OUTI_Y_X2 0  /* x2 [m] */
#define PAPER_OUTI_Y_Y2 1  /* y2 [m] */
#define PAPER_OUTI_Y_Z2 2  /* z2 [m] */
#define PAPER_OUTI_Y_ROLL2 3  /* roll2 [rad] */
#define PAPER_OUTI_Y_PITCH2 4  /* pitch2 [rad] */
#define PAPER_OUTI_Y_YAW2 5  /* yaw2 [rad] */
#define PAPER_OUTI_Y_U1 6  /* u1 */
#define PAPER_OUTI_Y_V1 7  /* v1 */
#define PAPER_OUTI_Y_U3 8  /* u3 */
#define PAPER_OUTI_Y_V3 9  /* v3 */
#define PAPER_OUTI_Y_Y_OFFSET 0  /* block y: y[0:10] */
#define PAPER_OUTI_Y_Y_SIZE 10
#define PAPER_OUTI_Y_LABELS {"x2 [m]", "y2 [m]", "z2 [m]", "roll2 [rad]", "pitch2 [rad]", "yaw2 [rad]", "u1", "v1", "u3", "v3"}  /* initialiser: char const *l[] = ... */

/* the law's parameters: params (23) */
#define PAPER_OUTI_NP 23  /* size of params */
#define PAPER_OUTI_P_KP_X2 0  /* Kp[x2] [1/s^2] */
#define PAPER_OUTI_P_KP_Y2 1  /* Kp[y2] [1/s^2] */
#define PAPER_OUTI_P_KP_Z2 2  /* Kp[z2] [1/s^2] */
#define PAPER_OUTI_P_KP_ROLL2 3  /* Kp[roll2] [1/s^2] */
#define PAPER_OUTI_P_KP_PITCH2 4  /* Kp[pitch2] [1/s^2] */
#define PAPER_OUTI_P_KP_YAW2 5  /* Kp[yaw2] [1/s^2] */
#define PAPER_OUTI_P_KP_U1 6  /* Kp[u1] [1/s^2] */
#define PAPER_OUTI_P_KP_V1 7  /* Kp[v1] [1/s^2] */
#define PAPER_OUTI_P_KP_U3 8  /* Kp[u3] [1/s^2] */
#define PAPER_OUTI_P_KP_V3 9  /* Kp[v3] [1/s^2] */
#define PAPER_OUTI_P_KD_X2 10  /* Kd[x2] [1/s] */
#define PAPER_OUTI_P_KD_Y2 11  /* Kd[y2] [1/s] */
#define PAPER_OUTI_P_KD_Z2 12  /* Kd[z2] [1/s] */
#define PAPER_OUTI_P_KD_ROLL2 13  /* Kd[roll2] [1/s] */
#define PAPER_OUTI_P_KD_PITCH2 14  /* Kd[pitch2] [1/s] */
#define PAPER_OUTI_P_KD_YAW2 15  /* Kd[yaw2] [1/s] */
#define PAPER_OUTI_P_KD_U1 16  /* Kd[u1] [1/s] */
#define PAPER_OUTI_P_KD_V1 17  /* Kd[v1] [1/s] */
#define PAPER_OUTI_P_KD_U3 18  /* Kd[u3] [1/s] */
#define PAPER_OUTI_P_KD_V3 19  /* Kd[v3] [1/s] */
#define PAPER_OUTI_P_FN_MIN 20  /* fn_min [N] */
#define PAPER_OUTI_P_MU 21  /* mu */
#define PAPER_OUTI_P_CONE_MARGIN 22  /* cone_margin */
#define PAPER_OUTI_P_KP_OFFSET 0  /* block Kp: params[0:10] */
#define PAPER_OUTI_P_KP_SIZE 10
#define PAPER_OUTI_P_KD_OFFSET 10  /* block Kd: params[10:20] */
#define PAPER_OUTI_P_KD_SIZE 10
#define PAPER_OUTI_P_FN_MIN_OFFSET 20  /* block fn_min: params[20:21] */
#define PAPER_OUTI_P_FN_MIN_SIZE 1
#define PAPER_OUTI_P_MU_OFFSET 21  /* block mu: params[21:22] */
#define PAPER_OUTI_P_MU_SIZE 1
#define PAPER_OUTI_P_CONE_MARGIN_OFFSET 22  /* block cone_margin: params[22:23] */
#define PAPER_OUTI_P_CONE_MARGIN_SIZE 1
#define PAPER_OUTI_P_LABELS {"Kp[x2] [1/s^2]", "Kp[y2] [1/s^2]", "Kp[z2] [1/s^2]", "Kp[roll2] [1/s^2]", "Kp[pitch2] [1/s^2]", "Kp[yaw2] [1/s^2]", "Kp[u1] [1/s^2]", "Kp[v1] [1/s^2]", "Kp[u3] [1/s^2]", "Kp[v3] [1/s^2]", "Kd[x2] [1/s]", "Kd[y2] [1/s]", "Kd[z2] [1/s]", "Kd[roll2] [1/s]", "Kd[pitch2] [1/s]", "Kd[yaw2] [1/s]", "Kd[u1] [1/s]", "Kd[v1] [1/s]", "Kd[u3] [1/s]", "Kd[v3] [1/s]", "fn_min [N]", "mu", "cone_margin"}  /* initialiser: char const *l[] = ... */

/* the inputs tau (the arms' generalised forces): tau (12) */
#define PAPER_OUTI_NTAU 12  /* size of tau */
#define PAPER_OUTI_TAU_X1 0  /* tau[x1] [N] */
#define PAPER_OUTI_TAU_Y1 1  /* tau[y1] [N] */
#define PAPER_OUTI_TAU_Z1 2  /* tau[z1] [N] */
#define PAPER_OUTI_TAU_ROLL1 3  /* tau[roll1] [N m] */
#define PAPER_OUTI_TAU_PITCH1 4  /* tau[pitch1] [N m] */
#define PAPER_OUTI_TAU_YAW1 5  /* tau[yaw1] [N m] */
#define PAPER_OUTI_TAU_X3 6  /* tau[x3] [N] */
#define PAPER_OUTI_TAU_Y3 7  /* tau[y3] [N] */
#define PAPER_OUTI_TAU_Z3 8  /* tau[z3] [N] */
#define PAPER_OUTI_TAU_ROLL3 9  /* tau[roll3] [N m] */
#define PAPER_OUTI_TAU_PITCH3 10  /* tau[pitch3] [N m] */
#define PAPER_OUTI_TAU_YAW3 11  /* tau[yaw3] [N m] */
#define PAPER_OUTI_TAU_ARM1_FORCE_OFFSET 0  /* block arm1_force: tau[0:3] */
#define PAPER_OUTI_TAU_ARM1_FORCE_SIZE 3
#define PAPER_OUTI_TAU_ARM1_TORQUE_OFFSET 3  /* block arm1_torque: tau[3:6] */
#define PAPER_OUTI_TAU_ARM1_TORQUE_SIZE 3
#define PAPER_OUTI_TAU_ARM2_FORCE_OFFSET 6  /* block arm2_force: tau[6:9] */
#define PAPER_OUTI_TAU_ARM2_FORCE_SIZE 3
#define PAPER_OUTI_TAU_ARM2_TORQUE_OFFSET 9  /* block arm2_torque: tau[9:12] */
#define PAPER_OUTI_TAU_ARM2_TORQUE_SIZE 3
#define PAPER_OUTI_TAU_ARM1_OFFSET 0  /* block arm1: tau[0:6] */
#define PAPER_OUTI_TAU_ARM1_SIZE 6
#define PAPER_OUTI_TAU_ARM2_OFFSET 6  /* block arm2: tau[6:12] */
#define PAPER_OUTI_TAU_ARM2_SIZE 6
#define PAPER_OUTI_TAU_LABELS {"tau[x1] [N]", "tau[y1] [N]", "tau[z1] [N]", "tau[roll1] [N m]", "tau[pitch1] [N m]", "tau[yaw1] [N m]", "tau[x3] [N]", "tau[y3] [N]", "tau[z3] [N]", "tau[roll3] [N m]", "tau[pitch3] [N m]", "tau[yaw3] [N m]"}  /* initialiser: char const *l[] = ... */

/* the contact forces lambda (object's contact frames): lambda (8) */
#define PAPER_OUTI_NLAM 8  /* size of lambda */
#define PAPER_OUTI_LAM_F1X 0  /* F1x [N] */
#define PAPER_OUTI_LAM_F1Y 1  /* F1y [N] */
#define PAPER_OUTI_LAM_F1Z 2  /* F1z [N] */
#define PAPER_OUTI_LAM_M1Z 3  /* M1z [N m] */
#define PAPER_OUTI_LAM_F2X 4  /* F2x [N] */
#define PAPER_OUTI_LAM_F2Y 5  /* F2y [N] */
#define PAPER_OUTI_LAM_F2Z 6  /* F2z [N] */
#define PAPER_OUTI_LAM_M2Z 7  /* M2z [N m] */
#define PAPER_OUTI_LAM_FT1_OFFSET 0  /* block Ft1: lambda[0:2] */
#define PAPER_OUTI_LAM_FT1_SIZE 2
#define PAPER_OUTI_LAM_FN1_OFFSET 2  /* block Fn1: lambda[2:3] */
#define PAPER_OUTI_LAM_FN1_SIZE 1
#define PAPER_OUTI_LAM_MZ1_OFFSET 3  /* block Mz1: lambda[3:4] */
#define PAPER_OUTI_LAM_MZ1_SIZE 1
#define PAPER_OUTI_LAM_FT2_OFFSET 4  /* block Ft2: lambda[4:6] */
#define PAPER_OUTI_LAM_FT2_SIZE 2
#define PAPER_OUTI_LAM_FN2_OFFSET 6  /* block Fn2: lambda[6:7] */
#define PAPER_OUTI_LAM_FN2_SIZE 1
#define PAPER_OUTI_LAM_MZ2_OFFSET 7  /* block Mz2: lambda[7:8] */
#define PAPER_OUTI_LAM_MZ2_SIZE 1
#define PAPER_OUTI_LAM_CONTACT1_OFFSET 0  /* block contact1: lambda[0:4] */
#define PAPER_OUTI_LAM_CONTACT1_SIZE 4
#define PAPER_OUTI_LAM_CONTACT2_OFFSET 4  /* block contact2: lambda[4:8] */
#define PAPER_OUTI_LAM_CONTACT2_SIZE 4
#define PAPER_OUTI_LAM_LABELS {"F1x [N]", "F1y [N]", "F1z [N]", "M1z [N m]", "F2x [N]", "F2y [N]", "F2z [N]", "M2z [N m]"}  /* initialiser: char const *l[] = ... */

/* the RK4 step's stacked reference r: r (30) */
#define PAPER_OUTI_NREF 30  /* size of r */
#define PAPER_OUTI_REF_YD_OFFSET 0  /* block yd: r[0:10] */
#define PAPER_OUTI_REF_YD_SIZE 10
#define PAPER_OUTI_REF_YD_DOT_OFFSET 10  /* block yd_dot: r[10:20] */
#define PAPER_OUTI_REF_YD_DOT_SIZE 10
#define PAPER_OUTI_REF_YD_DDOT_OFFSET 20  /* block yd_ddot: r[20:30] */
#define PAPER_OUTI_REF_YD_DDOT_SIZE 10

/* paper_outI_law: (x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok) */
#define PAPER_OUTI_LAW_N_IN 5
#define PAPER_OUTI_LAW_N_OUT 3
#define PAPER_OUTI_LAW_IN_X 0  /* x (38) */
#define PAPER_OUTI_LAW_IN_X_SIZE 38
#define PAPER_OUTI_LAW_IN_YD 1  /* yd (10) */
#define PAPER_OUTI_LAW_IN_YD_SIZE 10
#define PAPER_OUTI_LAW_IN_YD_DOT 2  /* yd_dot (10) */
#define PAPER_OUTI_LAW_IN_YD_DOT_SIZE 10
#define PAPER_OUTI_LAW_IN_YD_DDOT 3  /* yd_ddot (10) */
#define PAPER_OUTI_LAW_IN_YD_DDOT_SIZE 10
#define PAPER_OUTI_LAW_IN_PARAMS 4  /* params (23) */
#define PAPER_OUTI_LAW_IN_PARAMS_SIZE 23
#define PAPER_OUTI_LAW_OUT_TAU 0  /* tau (12) */
#define PAPER_OUTI_LAW_OUT_TAU_SIZE 12
#define PAPER_OUTI_LAW_OUT_LAMBDA 1  /* lambda (8) */
#define PAPER_OUTI_LAW_OUT_LAMBDA_SIZE 8
#define PAPER_OUTI_LAW_OUT_CONE_OK 2  /* cone_ok (1) */
#define PAPER_OUTI_LAW_OUT_CONE_OK_SIZE 1

/* paper_outI_closed_loop: (x, yd, yd_dot, yd_ddot, params) -> (xdot) */
#define PAPER_OUTI_CLOSED_LOOP_N_IN 5
#define PAPER_OUTI_CLOSED_LOOP_N_OUT 1
#define PAPER_OUTI_CLOSED_LOOP_IN_X 0  /* x (38) */
#define PAPER_OUTI_CLOSED_LOOP_IN_X_SIZE 38
#define PAPER_OUTI_CLOSED_LOOP_IN_YD 1  /* yd (10) */
#define PAPER_OUTI_CLOSED_LOOP_IN_YD_SIZE 10
#define PAPER_OUTI_CLOSED_LOOP_IN_YD_DOT 2  /* yd_dot (10) */
#define PAPER_OUTI_CLOSED_LOOP_IN_YD_DOT_SIZE 10
#define PAPER_OUTI_CLOSED_LOOP_IN_YD_DDOT 3  /* yd_ddot (10) */
#define PAPER_OUTI_CLOSED_LOOP_IN_YD_DDOT_SIZE 10
#define PAPER_OUTI_CLOSED_LOOP_IN_PARAMS 4  /* params (23) */
#define PAPER_OUTI_CLOSED_LOOP_IN_PARAMS_SIZE 23
#define PAPER_OUTI_CLOSED_LOOP_OUT_XDOT 0  /* xdot (38) */
#define PAPER_OUTI_CLOSED_LOOP_OUT_XDOT_SIZE 38

/* paper_outI_rk4_step: (x, r0, r1, r2, params) -> (x_next) */
#define PAPER_OUTI_RK4_STEP_N_IN 5
#define PAPER_OUTI_RK4_STEP_N_OUT 1
#define PAPER_OUTI_RK4_STEP_IN_X 0  /* x (38) */
#define PAPER_OUTI_RK4_STEP_IN_X_SIZE 38
#define PAPER_OUTI_RK4_STEP_IN_R0 1  /* r0 (30) */
#define PAPER_OUTI_RK4_STEP_IN_R0_SIZE 30
#define PAPER_OUTI_RK4_STEP_IN_R1 2  /* r1 (30) */
#define PAPER_OUTI_RK4_STEP_IN_R1_SIZE 30
#define PAPER_OUTI_RK4_STEP_IN_R2 3  /* r2 (30) */
#define PAPER_OUTI_RK4_STEP_IN_R2_SIZE 30
#define PAPER_OUTI_RK4_STEP_IN_PARAMS 4  /* params (23) */
#define PAPER_OUTI_RK4_STEP_IN_PARAMS_SIZE 23
#define PAPER_OUTI_RK4_STEP_OUT_X_NEXT 0  /* x_next (38) */
#define PAPER_OUTI_RK4_STEP_OUT_X_NEXT_SIZE 38

/* paper_outI_rollout: (x0, R0, R1, R2, params) -> (X) */
#define PAPER_OUTI_ROLLOUT_N_IN 5
#define PAPER_OUTI_ROLLOUT_N_OUT 1
#define PAPER_OUTI_ROLLOUT_IN_X0 0  /* x0 (38) */
#define PAPER_OUTI_ROLLOUT_IN_X0_SIZE 38
#define PAPER_OUTI_ROLLOUT_IN_R0 1  /* R0 (30 x 3000, column-major) */
#define PAPER_OUTI_ROLLOUT_IN_R0_SIZE 90000
#define PAPER_OUTI_ROLLOUT_IN_R1 2  /* R1 (30 x 3000, column-major) */
#define PAPER_OUTI_ROLLOUT_IN_R1_SIZE 90000
#define PAPER_OUTI_ROLLOUT_IN_R2 3  /* R2 (30 x 3000, column-major) */
#define PAPER_OUTI_ROLLOUT_IN_R2_SIZE 90000
#define PAPER_OUTI_ROLLOUT_IN_PARAMS 4  /* params (23) */
#define PAPER_OUTI_ROLLOUT_IN_PARAMS_SIZE 23
#define PAPER_OUTI_ROLLOUT_OUT_X 0  /* X (38 x 3000, column-major) */
#define PAPER_OUTI_ROLLOUT_OUT_X_SIZE 114000

/* paper_f: (x) -> (f) */
#define PAPER_OUTI_F_N_IN 1
#define PAPER_OUTI_F_N_OUT 1
#define PAPER_OUTI_F_IN_X 0  /* x (38) */
#define PAPER_OUTI_F_IN_X_SIZE 38
#define PAPER_OUTI_F_OUT_F 0  /* f (38) */
#define PAPER_OUTI_F_OUT_F_SIZE 38

/* paper_g: (x) -> (g) */
#define PAPER_OUTI_G_N_IN 1
#define PAPER_OUTI_G_N_OUT 1
#define PAPER_OUTI_G_IN_X 0  /* x (38) */
#define PAPER_OUTI_G_IN_X_SIZE 38
#define PAPER_OUTI_G_OUT_G 0  /* g (38 x 12, column-major) */
#define PAPER_OUTI_G_OUT_G_SIZE 456

/* paper_contact_forces: (x, tau) -> (lambda, qdd) */
#define PAPER_OUTI_CONTACT_FORCES_N_IN 2
#define PAPER_OUTI_CONTACT_FORCES_N_OUT 2
#define PAPER_OUTI_CONTACT_FORCES_IN_X 0  /* x (38) */
#define PAPER_OUTI_CONTACT_FORCES_IN_X_SIZE 38
#define PAPER_OUTI_CONTACT_FORCES_IN_TAU 1  /* tau (12) */
#define PAPER_OUTI_CONTACT_FORCES_IN_TAU_SIZE 12
#define PAPER_OUTI_CONTACT_FORCES_OUT_LAMBDA 0  /* lambda (8) */
#define PAPER_OUTI_CONTACT_FORCES_OUT_LAMBDA_SIZE 8
#define PAPER_OUTI_CONTACT_FORCES_OUT_QDD 1  /* qdd (18) */
#define PAPER_OUTI_CONTACT_FORCES_OUT_QDD_SIZE 18

#endif /* PAPER_OUTI_LAYOUT_H */
