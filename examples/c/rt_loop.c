/* The real-time pattern: the generated controller in a fixed-rate loop.
 *
 *   rt_loop INPUT.txt [--free-run] [--rt]
 *
 * A digital controller on a robot (sampled-data control, what casroll's
 * Simulator(..., control_rate=1/dt) simulates): once per period dt (the input file's, 1 ms)
 *   1. sense   read the state x (here: from a simulated robot),
 *   2. plan    the reference r = [yd; yd'; yd''] at t,
 *   3. control tau = law(x, r, params)            paper_outI_rt_law: no allocation,
 *   4. act     hold tau for the period            no system call, no lock
 *   5. wait    for the next period's absolute deadline (clock_nanosleep, TIMER_ABSTIME:
 *              no drift; a late period is counted, the schedule kept).
 * Everything the loop touches is allocated once, before it (static storage, below); the
 * loop itself never allocates and never prints: the ticks it logs go to a fixed buffer
 * printed after the loop. On a real robot, steps 1 and 4 are the drivers' I/O; here the
 * robot is simulated by the system's own dynamics x' = f(x) + g(x) tau (paper_f, paper_g,
 * generated with the law), one classical RK4 step per period with tau held.
 *
 * Options: --free-run skips step 5 (a simulation as fast as the CPU goes: the same
 * numbers); --rt locks the process' memory (mlockall) and asks for SCHED_FIFO priority
 * 80 (Linux; needs the privilege, e.g. root or an rtprio limit; a warning otherwise). On
 * a PREEMPT_RT kernel, with an isolated CPU, this is how the loop would run on hardware.
 *
 * Output, one "key: values" line each (%.17g): every LOG_EVERY-th tick k, the state
 * before it (rt_x[k]), the law's tau, lambda and cone_ok at it, and the state after the
 * period (rt_x_next[k]); the final state; the law's time per call (wall clock: what the
 * deadline sees) and the lateness of the wake-ups [us].
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef __linux__
#include <sched.h>
#include <sys/mman.h>
#endif

#include "example_io.h"
#include "paper_outI_rt.h"

enum { LOG_EVERY = 250, MAX_LOG = 64 };

/* One logged tick. */
typedef struct {
  long k;
  double t, x[NX], tau[NTAU], lam[NLAM], cone_ok, x_next[NX];
} tick_log_t;

/* Everything the loop uses, allocated once: static storage (no heap, no large stack). */
static paper_outI_rt_law_t law; /* the controller's work memory */
static paper_outI_rt_f_t plant_f; /* the simulated robot */
static paper_outI_rt_g_t plant_g;
static double plant_fx[NX], plant_gx[NX * NTAU]; /* g is NX x NTAU, column-major */
static tick_log_t tick_log[MAX_LOG];

static double now_s(clockid_t id) {
  struct timespec t;
  clock_gettime(id, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void add_ns(struct timespec *t, long ns) {
  t->tv_nsec += ns;
  while (t->tv_nsec >= 1000000000L) {
    t->tv_nsec -= 1000000000L;
    t->tv_sec += 1;
  }
}

/* The simulated robot: xdot = f(x) + g(x) tau. */
static int plant_rate(const double *x, const double *tau, double *xdot) {
  if (paper_outI_rt_f(&plant_f, x, plant_fx) || paper_outI_rt_g(&plant_g, x, plant_gx)) return 1;
  for (int i = 0; i < NX; ++i) {
    double s = plant_fx[i];
    for (int j = 0; j < NTAU; ++j) s += plant_gx[i + NX * j] * tau[j];
    xdot[i] = s;
  }
  return 0;
}

/* One classical RK4 step of length h of the robot, tau held. */
static int plant_step(double *x, const double *tau, double h) {
  double k1[NX], k2[NX], k3[NX], k4[NX], xs[NX];
  int i;
  if (plant_rate(x, tau, k1)) return 1;
  for (i = 0; i < NX; ++i) xs[i] = x[i] + h / 2 * k1[i];
  if (plant_rate(xs, tau, k2)) return 1;
  for (i = 0; i < NX; ++i) xs[i] = x[i] + h / 2 * k2[i];
  if (plant_rate(xs, tau, k3)) return 1;
  for (i = 0; i < NX; ++i) xs[i] = x[i] + h * k3[i];
  if (plant_rate(xs, tau, k4)) return 1;
  for (i = 0; i < NX; ++i) x[i] = x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
  return 0;
}

static void realtime_setup(void) {
#ifdef __linux__
  struct sched_param sp;
  memset(&sp, 0, sizeof sp);
  sp.sched_priority = 80;
  if (mlockall(MCL_CURRENT | MCL_FUTURE))
    fprintf(stderr, "warning: mlockall failed (no privilege?): memory may page\n");
  if (sched_setscheduler(0, SCHED_FIFO, &sp))
    fprintf(stderr, "warning: SCHED_FIFO refused (no privilege?): normal scheduling\n");
#else
  fprintf(stderr, "warning: --rt is for Linux; ignored\n");
#endif
}

int main(int argc, char **argv) {
  example_input_t in;
  int paced = 1, rt = 0;
  const char *path = NULL;
  for (int i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--free-run"))
      paced = 0;
    else if (!strcmp(argv[i], "--rt"))
      rt = 1;
    else if (!path && argv[i][0] != '-')
      path = argv[i];
    else {
      fprintf(stderr, "usage: %s INPUT.txt [--free-run] [--rt]\n", argv[0]);
      return 2;
    }
  }
  if (!path || read_input(path, &in)) {
    fprintf(stderr, "usage: %s INPUT.txt [--free-run] [--rt]: %s unreadable, or not %d numbers "
                    "(see casroll.codegen.example_input)\n", argv[0], path ? path : "no input", NIN);
    return 2;
  }
  const double dt = in.dt;
  const long period_ns = lround(dt * 1e9), n_ticks = PAPER_OUTI_ROLLOUT_STEPS;
  if (!(dt > 0) || period_ns < 1) {
    fprintf(stderr, "%s: the period dt must be positive, got %g\n", path, dt);
    return 2;
  }

  /* Once, before the loop: the work memory of every call, checked against the headers. */
  if (paper_outI_rt_law_init(&law) || paper_outI_rt_f_init(&plant_f) ||
      paper_outI_rt_g_init(&plant_g)) {
    fprintf(stderr, "the generated headers and code do not match: rebuild from one folder\n");
    return 1;
  }
  if (rt) realtime_setup();

  double x[NX], r[NR], tau[NTAU], lam[NLAM], cone_ok;
  double law_s_max = 0, law_s_sum = 0, late_s_max = 0;
  long n_log = 0, missed = 0, cone_misses = 0;
  memcpy(x, in.x0, sizeof x);
  struct timespec next;
  clock_gettime(CLOCK_MONOTONIC, &next);

  for (long k = 0; k < n_ticks; ++k) {
    const double t = (double)k * dt;
    /* 1. sense: the robot's state is x. 2. plan: the reference at t. */
    reference(&in, t, r);
    /* 3. control */
    const double c0 = now_s(CLOCK_MONOTONIC);
    int status = paper_outI_rt_law(&law, x, r + PAPER_OUTI_REF_YD_OFFSET,
                                   r + PAPER_OUTI_REF_YD_DOT_OFFSET,
                                   r + PAPER_OUTI_REF_YD_DDOT_OFFSET, in.p, tau, lam, &cone_ok);
    const double c1 = now_s(CLOCK_MONOTONIC) - c0;
    if (status) { /* a real controller would now command a safe stop */
      fprintf(stderr, "tick %ld: the control law failed (status %d)\n", k, status);
      return 1;
    }
    law_s_max = fmax(law_s_max, c1);
    law_s_sum += c1;
    cone_misses += cone_ok == 0; /* the least-bad squeeze: a friction cone is left */
    tick_log_t *log = (k % LOG_EVERY == 0 && n_log < MAX_LOG) ? &tick_log[n_log++] : NULL;
    if (log) {
      log->k = k, log->t = t, log->cone_ok = cone_ok;
      memcpy(log->x, x, sizeof x);
      memcpy(log->tau, tau, sizeof tau);
      memcpy(log->lam, lam, sizeof lam);
    }
    /* 4. act: tau is held for the period; the simulated robot moves. */
    if (plant_step(x, tau, dt)) {
      fprintf(stderr, "tick %ld: the simulated robot's dynamics failed\n", k);
      return 1;
    }
    if (log) memcpy(log->x_next, x, sizeof x);
    /* 5. wait for the next period (absolute deadline). */
    if (paced) {
      add_ns(&next, period_ns);
      struct timespec now;
      clock_gettime(CLOCK_MONOTONIC, &now);
      if (now.tv_sec > next.tv_sec || (now.tv_sec == next.tv_sec && now.tv_nsec > next.tv_nsec))
        ++missed; /* late: the next period starts at once */
      else
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL)) {
        } /* EINTR: sleep again */
      clock_gettime(CLOCK_MONOTONIC, &now);
      const double late = (double)(now.tv_sec - next.tv_sec) + 1e-9 * (double)(now.tv_nsec - next.tv_nsec);
      late_s_max = fmax(late_s_max, late);
    }
  }

  /* After the loop: report (printing is not real-time safe, so it waits until here). */
  char key[64];
  double ticks = (double)n_ticks;
  print_vector("rt_ticks", &ticks, 1);
  print_vector("rt_period_s", &dt, 1);
  for (long i = 0; i < n_log; ++i) {
    const tick_log_t *g = &tick_log[i];
    snprintf(key, sizeof key, "rt_x[%ld]", g->k), print_vector(key, g->x, NX);
    snprintf(key, sizeof key, "rt_tau[%ld]", g->k), print_vector(key, g->tau, NTAU);
    snprintf(key, sizeof key, "rt_lambda[%ld]", g->k), print_vector(key, g->lam, NLAM);
    snprintf(key, sizeof key, "rt_cone_ok[%ld]", g->k), print_vector(key, &g->cone_ok, 1);
    snprintf(key, sizeof key, "rt_x_next[%ld]", g->k), print_vector(key, g->x_next, NX);
  }
  print_vector("rt_final_state", x, NX);
  printf("rt_final_object_height_m: %.17g\n", x[PAPER_OUTI_X_Z2]);
  printf("rt_cone_misses: %ld\n", cone_misses);
  printf("rt_law_wall_us: mean %.2f max %.2f\n", 1e6 * law_s_sum / (double)n_ticks, 1e6 * law_s_max);
  if (paced)
    printf("rt_wakeup_late_us_max: %.1f (missed deadlines: %ld of %ld)\n", 1e6 * late_s_max, missed,
           n_ticks);
  paper_outI_rt_law_free(&law);
  paper_outI_rt_f_free(&plant_f);
  paper_outI_rt_g_free(&plant_g);
  return 0;
}
