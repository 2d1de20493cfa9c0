/* A direct-summation N-body code as GRAPE-5 users wrote them: a Plummer sphere integrated
 * with the leapfrog, forces from the g5_* calls, energy printed.
 *
 *   scripts/install-lib.sh $HOME/progrape
 *   export PKG_CONFIG_PATH=$HOME/progrape/lib/pkgconfig LD_LIBRARY_PATH=$HOME/progrape/lib
 *   cc examples/c/plummer.c $(pkg-config --cflags --libs progrape) -lm -o plummer
 *   PROGRAPE_DEVICE=mock ./plummer [N [steps [dt]]]
 *
 * N-body units (G = M = 1, E = -1/4), equal masses, softening eps = 1/64. The Plummer
 * model is drawn as Aarseth, Henon & Wielen (1974) describe it, radii truncated at 10
 * scale lengths. The range is set so that every separation stays under half of it, and
 * widened (with the j-particles set again) when a particle drifts out. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "gp5util.h"

static unsigned long long rng_state = 88172645463325252ULL;

static double uniform(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (double)(rng_state >> 11) / 9007199254740992.0;
}

static void isotropic(double r, double *v) {
  double z = 2.0 * uniform() - 1.0, phi = 2.0 * M_PI * uniform();
  double s = sqrt(1.0 - z * z);
  v[0] = r * s * cos(phi);
  v[1] = r * s * sin(phi);
  v[2] = r * z;
}

static void plummer(int n, double (*x)[3], double (*v)[3], double *m) {
  const double scale = 3.0 * M_PI / 16.0; /* Plummer units to N-body units */
  double cm[6] = {0, 0, 0, 0, 0, 0};
  for (int i = 0; i < n; i++) {
    double r;
    do {
      r = 1.0 / sqrt(pow(uniform() * 0.999999 + 1e-9, -2.0 / 3.0) - 1.0);
    } while (r > 10.0);
    isotropic(r * scale, x[i]);
    double q, g;
    do {
      q = uniform();
      g = 0.1 * uniform();
    } while (g > q * q * pow(1.0 - q * q, 3.5));
    double ve = sqrt(2.0) * pow(1.0 + r * r, -0.25);
    isotropic(q * ve / sqrt(scale), v[i]);
    m[i] = 1.0 / n;
    for (int k = 0; k < 3; k++) {
      cm[k] += m[i] * x[i][k];
      cm[3 + k] += m[i] * v[i][k];
    }
  }
  for (int i = 0; i < n; i++)
    for (int k = 0; k < 3; k++) {
      x[i][k] -= cm[k];
      v[i][k] -= cm[3 + k];
    }
}

static double extent(int n, double (*x)[3]) {
  double r = 0.0;
  for (int i = 0; i < n; i++)
    for (int k = 0; k < 3; k++)
      if (fabs(x[i][k]) > r) r = fabs(x[i][k]);
  return r;
}

static double xmax_set = 0.0;

/* The range [-xmax, xmax): separations up to 2 max|x| stay under half of it (xmax). */
static void range_for(int n, double (*x)[3], double *m) {
  double r = extent(n, x);
  if (2.0 * r * 1.01 < xmax_set) return;
  xmax_set = 4.0 * r;
  g5_set_range(-xmax_set, xmax_set, m[0] / 16384.0);
  g5_set_xmj(0, n, x, m);
}

static void forces(int n, double (*x)[3], double *m, double (*a)[3], double *p) {
  range_for(n, x, m);
  g5_set_xmj(0, n, x, m);
  g5_set_n(n);
  g5_calculate_force_on_x(x, a, p, n);
}

static double energy(int n, double (*v)[3], double *m, double *p, double eps) {
  double ek = 0.0, ep = 0.0;
  for (int i = 0; i < n; i++) {
    ek += 0.5 * m[i] * (v[i][0] * v[i][0] + v[i][1] * v[i][1] + v[i][2] * v[i][2]);
    /* GRAPE-5 returns the potential positive, with the self term m_i / eps. */
    ep -= 0.5 * m[i] * (p[i] - m[i] / eps);
  }
  return ek + ep;
}

int main(int argc, char **argv) {
  int n = argc > 1 ? atoi(argv[1]) : 1024;
  int steps = argc > 2 ? atoi(argv[2]) : 32;
  double dt = argc > 3 ? atof(argv[3]) : 1.0 / 128.0;
  const double eps = 1.0 / 64.0;
  if (n < 2 || steps < 0 || !(dt > 0.0)) {
    fprintf(stderr, "usage: %s [N >= 2 [steps [dt]]]\n", argv[0]);
    return 2;
  }
  double (*x)[3] = malloc(sizeof(double[3]) * n);
  double (*v)[3] = malloc(sizeof(double[3]) * n);
  double (*a)[3] = malloc(sizeof(double[3]) * n);
  double *m = malloc(sizeof(double) * n);
  double *p = malloc(sizeof(double) * n);
  if (!x || !v || !a || !m || !p) return 2;
  plummer(n, x, v, m);

  g5_open();
  g5_set_eps_to_all(eps);
  printf("plummer: N = %d, %d steps of dt = %g, eps = %g; %d pipelines, j-memory %d, %d board(s)\n",
         n, steps, dt, eps, g5_get_number_of_pipelines(), g5_get_jmemsize(),
         g5_get_number_of_boards());
  forces(n, x, m, a, p);
  double e0 = energy(n, v, m, p, eps);
  printf("t = %8.4f  E = %.10f\n", 0.0, e0);
  for (int s = 1; s <= steps; s++) {
    for (int i = 0; i < n; i++)
      for (int k = 0; k < 3; k++) {
        v[i][k] += 0.5 * dt * a[i][k];
        x[i][k] += dt * v[i][k];
      }
    forces(n, x, m, a, p);
    for (int i = 0; i < n; i++)
      for (int k = 0; k < 3; k++) v[i][k] += 0.5 * dt * a[i][k];
    if (s % 8 == 0 || s == steps) printf("t = %8.4f  E = %.10f\n", s * dt, energy(n, v, m, p, eps));
  }
  double e1 = energy(n, v, m, p, eps);
  printf("relative energy error |E - E0| / |E0| = %.3e\n", fabs((e1 - e0) / e0));
  g5_close();
  free(x); free(v); free(a); free(m); free(p);
  return 0;
}
