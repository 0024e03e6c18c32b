/* Time the generated control law in a tight C loop.
 *
 *   bench_law INPUT.txt [CALLS]
 *
 * Evaluates the law (through its allocation-free wrapper, paper_outI_rt.h) at the input's
 * x0 with the reference at t = 0, CALLS times (default 200000), and prints the time per
 * call [ns], CPU time and wall time.
 */
#define _POSIX_C_SOURCE 200809L
#include <time.h>

#include "example_io.h"
#include "paper_outI_rt.h"

static double clock_s(clockid_t id) {
  struct timespec t;
  clock_gettime(id, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv) {
  static paper_outI_rt_law_t law;
  example_input_t in;
  double r[NR], tau[NTAU], lam[NLAM], ok;
  if (argc < 2 || read_input(argv[1], &in)) {
    fprintf(stderr, "usage: %s INPUT.txt [CALLS] (see casroll.codegen.example_input)\n", argv[0]);
    return 2;
  }
  long calls = argc > 2 ? atol(argv[2]) : 200000;
  if (calls < 1) {
    fprintf(stderr, "%s: CALLS must be a positive integer, got %s\n", argv[0], argv[2]);
    return 2;
  }
  if (paper_outI_rt_law_init(&law)) {
    fprintf(stderr, "the generated headers and code do not match: rebuild from one folder\n");
    return 1;
  }
  reference(&in, 0.0, r);
  const double *yd = r + PAPER_OUTI_REF_YD_OFFSET, *yd_dot = r + PAPER_OUTI_REF_YD_DOT_OFFSET;
  const double *yd_ddot = r + PAPER_OUTI_REF_YD_DDOT_OFFSET;
  if (paper_outI_rt_law(&law, in.x0, yd, yd_dot, yd_ddot, in.p, tau, lam, &ok)) return 1;
  double c0 = clock_s(CLOCK_PROCESS_CPUTIME_ID), w0 = clock_s(CLOCK_MONOTONIC);
  for (long i = 0; i < calls; ++i) paper_outI_rt_law(&law, in.x0, yd, yd_dot, yd_ddot, in.p, tau, lam, &ok);
  double c1 = clock_s(CLOCK_PROCESS_CPUTIME_ID), w1 = clock_s(CLOCK_MONOTONIC);
  printf("calls: %ld\n", calls);
  printf("cpu_ns_per_call: %.1f\n", 1e9 * (c1 - c0) / (double)calls);
  printf("wall_ns_per_call: %.1f\n", 1e9 * (w1 - w0) / (double)calls);
  print_vector("law_tau", tau, NTAU);
  print_vector("law_cone_ok", &ok, 1);
  paper_outI_rt_law_free(&law);
  return 0;
}
