/* Time the generated control law in a tight C loop.
 *
 *   bench_law INPUT.txt [CALLS]
 *
 * Evaluates paper_outI_law at the input's x0 with the reference at t = 0, CALLS times
 * (default 200000), and prints the time per call [ns], CPU time and wall time.
 */
#include <time.h>

#include "example_io.h"
#include "paper_outI_control.h"

static double clock_s(clockid_t id) {
  struct timespec t;
  clock_gettime(id, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv) {
  example_input_t in;
  double r[NR], tau[12], lam[8], ok;
  if (argc < 2 || read_input(argv[1], &in)) {
    fprintf(stderr, "usage: %s INPUT.txt [CALLS] (see casroll.codegen.example_input)\n", argv[0]);
    return 2;
  }
  long calls = argc > 2 ? atol(argv[2]) : 200000;
  reference(in.q, 0.0, r);
  casadi_int na, nr, niw, nw;
  paper_outI_law_work(&na, &nr, &niw, &nw);
  const casadi_real **arg = calloc((size_t)na + 1, sizeof *arg);
  casadi_real **res = calloc((size_t)nr + 1, sizeof *res);
  casadi_int *iw = calloc((size_t)niw + 1, sizeof *iw);
  casadi_real *w = calloc((size_t)nw + 1, sizeof *w);
  arg[0] = in.x0, arg[1] = r, arg[2] = r + NY, arg[3] = r + 2 * NY, arg[4] = in.p;
  res[0] = tau, res[1] = lam, res[2] = &ok;
  paper_outI_law(arg, res, iw, w, 0);
  double c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID), w0 = clock_s(CLOCK_MONOTONIC);
  for (long i = 0; i < calls; ++i) paper_outI_law(arg, res, iw, w, 0);
  double c1 = clock_s(CLOCK_PROCESS_CPUTIME_ID), w1 = clock_s(CLOCK_MONOTONIC);
  printf("calls: %ld\n", calls);
  printf("cpu_ns_per_call: %.1f\n", 1e9 * (c1 - c0) / (double)calls);
  printf("wall_ns_per_call: %.1f\n", 1e9 * (w1 - w0) / (double)calls);
  printf("tau0: %.17g cone_ok: %g\n", tau[0], ok);
  return 0;
}
