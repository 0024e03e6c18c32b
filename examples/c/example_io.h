/* Shared by the C examples: read the input file, evaluate the quintic reference. */
#ifndef CASROLL_EXAMPLE_IO_H
#define CASROLL_EXAMPLE_IO_H

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

enum { NX = 38, NY = 10, NP = 23, NR = 3 * NY, NIN = NX + NP + 1 + 4 * NY };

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

/* [y; y'; y''] (30) of the quintic reference at t, as casroll.control.references.Quintic.at. */
static void reference(const double q[NY][4], double t, double *r) {
  for (int i = 0; i < NY; ++i) {
    double y0 = q[i][0], dy = q[i][1] - q[i][0], t0 = q[i][2], dur = q[i][3] - q[i][2];
    if (dur <= 0) { /* a step at t0 */
      r[i] = y0 + dy * (t >= t0 ? 1.0 : 0.0);
      r[NY + i] = r[2 * NY + i] = 0.0;
      continue;
    }
    double s = fmin(fmax((t - t0) / dur, 0.0), 1.0);
    double b = 10 * pow(s, 3) - 15 * pow(s, 4) + 6 * pow(s, 5);
    double db = 30 * (s * s) - 60 * pow(s, 3) + 30 * pow(s, 4);
    double ddb = 60 * s - 180 * (s * s) + 120 * pow(s, 3);
    int inside = t > t0 && t < q[i][3];
    r[i] = y0 + dy * b;
    r[NY + i] = inside ? dy * db / dur : 0.0;
    r[2 * NY + i] = inside ? dy * ddb / (dur * dur) : 0.0;
  }
}

#endif
