/* Shared by the C examples: read the input file, evaluate the quintic reference.
 *
 * Sizes and indices come from paper_outI_layout.h (generated with the code): no literals.
 */
#ifndef CASROLL_EXAMPLE_IO_H
#define CASROLL_EXAMPLE_IO_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "paper_outI_layout.h"

enum {
  NX = PAPER_OUTI_NX,     /* state */
  NY = PAPER_OUTI_NY,     /* outputs (and each of yd, yd_dot, yd_ddot) */
  NP = PAPER_OUTI_NP,     /* law parameters */
  NTAU = PAPER_OUTI_NTAU, /* inputs */
  NLAM = PAPER_OUTI_NLAM, /* contact forces */
  NR = PAPER_OUTI_NREF,   /* stacked reference r = [yd; yd_dot; yd_ddot] */
  NIN = NX + NP + 1 + 4 * NY
};

/* The input file (casroll.codegen.example_input): x0, params, dt, reference. */
typedef struct {
  double x0[NX], p[NP], dt, q[NY][4]; /* q[i] = start, goal, t0, t1 of output i */
} example_input_t;

/* Read the input file; lines starting with '#' are comments. Returns 0 on success. */
static int read_input(const char *path, example_input_t *in) {
  double v[NIN];
  char line[4096];
  int k = 0;
  FILE *f = fopen(path, "r");
  if (!f) return -1;
  while (k < NIN && fgets(line, sizeof line, f)) {
    char *p = line, *end;
    if (line[0] == '#') continue;
    for (double x = strtod(p, &end); end != p && k < NIN; x = strtod(p, &end)) {
      v[k++] = x;
      p = end;
    }
  }
  fclose(f);
  if (k != NIN) return -1;
  for (int i = 0; i < NX; ++i) in->x0[i] = v[i];
  for (int i = 0; i < NP; ++i) in->p[i] = v[NX + i];
  in->dt = v[NX + NP];
  for (int i = 0; i < NY; ++i)
    for (int j = 0; j < 4; ++j) in->q[i][j] = v[NX + NP + 1 + 4 * i + j];
  return 0;
}

/* r = [yd; yd'; yd''] (NR) of the input's quintic reference at t, as
 * casroll.control.references.Quintic.at. No allocation: callable in a real-time loop. */
static void reference(const example_input_t *in, double t, double *r) {
  const double(*q)[4] = in->q;
  double *y = r + PAPER_OUTI_REF_YD_OFFSET, *yd = r + PAPER_OUTI_REF_YD_DOT_OFFSET;
  double *ydd = r + PAPER_OUTI_REF_YD_DDOT_OFFSET;
  for (int i = 0; i < NY; ++i) {
    double y0 = q[i][0], dy = q[i][1] - q[i][0], t0 = q[i][2], dur = q[i][3] - q[i][2];
    if (dur <= 0) { /* a step at t0 */
      y[i] = y0 + dy * (t >= t0 ? 1.0 : 0.0);
      yd[i] = ydd[i] = 0.0;
      continue;
    }
    double s = fmin(fmax((t - t0) / dur, 0.0), 1.0);
    double b = 10 * pow(s, 3) - 15 * pow(s, 4) + 6 * pow(s, 5);
    double db = 30 * (s * s) - 60 * pow(s, 3) + 30 * pow(s, 4);
    double ddb = 60 * s - 180 * (s * s) + 120 * pow(s, 3);
    int inside = t > t0 && t < q[i][3];
    y[i] = y0 + dy * b;
    yd[i] = inside ? dy * db / dur : 0.0;
    ydd[i] = inside ? dy * ddb / (dur * dur) : 0.0;
  }
}

/* One "key: values" line, %.17g (the tests and benchmarks parse these). */
static void print_vector(const char *key, const double *v, int n) {
  printf("%s:", key);
  for (int i = 0; i < n; ++i) printf(" %.17g", v[i]);
  printf("\n");
}

#endif
