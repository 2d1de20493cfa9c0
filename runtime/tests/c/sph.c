/* The SPH calls of the C ABI (progrape_sph_*): one force evaluation of a lattice in a
 * converging flow on a device (argv[1], default "mock") and on float64 ("native"), their
 * agreement, the viscosity's alpha and beta, the smoothing-length adaptation, and the
 * error paths (bad particles named, outputs untouched). Run by runtime/tests/c_sph.rs and scripts/c-examples.sh.
 * Prints "ok" lines; any failed check prints FAIL and exits 1; "sph: all ok" at the end. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "progrape.h"

static int failures = 0;

static void check(int cond, const char *what) {
  if (cond) {
    printf("ok %s\n", what);
  } else {
    printf("FAIL %s (last error: %s)\n", what, progrape_last_error());
    failures++;
  }
}

static int mentions(const char *needle) {
  return strstr(progrape_last_error(), needle) != NULL;
}

#define K 6
#define N (K * K * K)

struct out {
  double a[3 * N], dudt[N], rho[N], divv[N], curlv[3 * N], nnb[N];
};

static int step(PrograpeSph *s, const double *x, const double *v, const double *m,
                const double *u, const double *h, struct out *o) {
  return progrape_sph_step(s, N, x, v, m, u, h, o->a, o->dudt, o->rho, o->divv, o->curlv,
                           o->nnb);
}

int main(int argc, char **argv) {
  const char *device = argc > 1 ? argv[1] : "mock";
  static double x[3 * N], v[3 * N], m[N], u[N], h[N];
  const double d = 1.0 / K;
  int k = 0;
  for (int i = 0; i < K; i++)
    for (int j = 0; j < K; j++)
      for (int l = 0; l < K; l++, k++) {
        double p[3] = {(i + 0.5) * d, (j + 0.5) * d, (l + 0.5) * d};
        for (int c = 0; c < 3; c++) {
          x[3 * k + c] = p[c];
          v[3 * k + c] = -0.5 * (p[c] - 0.5); /* converging: div v = -1.5 */
        }
        m[k] = d * d * d;
        u[k] = 1.0;
        h[k] = 1.2 * d * (1.0 + 0.05 * ((k * 7) % 5 - 2) / 2.0);
      }

  PrograpeSph *s = NULL, *ref = NULL;
  int st = progrape_sph_open(device, 5.0 / 3.0, PROGRAPE_SPH_B, 32, &s);
  check(st == PROGRAPE_OK && s != NULL, "the device opens for SPH (algorithm B)");
  if (s == NULL) return 1;
  st = progrape_sph_open("native", 5.0 / 3.0, PROGRAPE_SPH_A, 0, &ref);
  check(st == PROGRAPE_OK && ref != NULL, "float64 opens (algorithm A)");
  if (ref == NULL) return 1;

  static struct out o, r;
  st = step(s, x, v, m, u, h, &o);
  check(st == PROGRAPE_OK, "a step on the device");
  st = step(ref, x, v, m, u, h, &r);
  check(st == PROGRAPE_OK, "a step in float64");

  /* The device against float64: float(8, 16) pipelines, so relative rms ~1e-4. */
  double drho = 0, srho = 0, da = 0, sa = 0, ddiv = 0, sdiv = 0;
  int same_nnb = 1, finite = 1;
  for (int q = 0; q < N; q++) {
    drho += pow(o.rho[q] - r.rho[q], 2);
    srho += pow(r.rho[q], 2);
    ddiv += pow(o.divv[q] - r.divv[q], 2);
    sdiv += pow(r.divv[q], 2);
    for (int c = 0; c < 3; c++) {
      da += pow(o.a[3 * q + c] - r.a[3 * q + c], 2);
      sa += pow(r.a[3 * q + c], 2);
      finite &= isfinite(o.a[3 * q + c]) && isfinite(o.curlv[3 * q + c]);
    }
    finite &= isfinite(o.dudt[q]) && isfinite(o.rho[q]);
    same_nnb &= fabs(o.nnb[q] - r.nnb[q]) <= 1.0;
  }
  printf("device %s: rho rms rel diff %.3e, div v %.3e, a %.3e\n", device, sqrt(drho / srho),
         sqrt(ddiv / sdiv), sqrt(da / sa));
  check(finite, "every result is finite");
  check(sqrt(drho / srho) < 1e-3, "rho agrees with float64");
  check(sqrt(ddiv / sdiv) < 1e-2, "div v agrees with float64");
  check(sqrt(da / sa) < 1e-2, "a agrees with float64");
  check(same_nnb, "neighbour counts agree within one (pairs at q = 2)");
  /* An interior particle (2, 2, 2): rho near 1, div v near -1.5. */
  int c0 = (2 * K + 2) * K + 2;
  printf("particle %d: rho %.5f div v %.5f nnb %.0f\n", c0, o.rho[c0], o.divv[c0], o.nnb[c0]);
  check(fabs(o.rho[c0] - 1.0) < 0.05, "interior density near 1");
  check(fabs(o.divv[c0] + 1.5) < 0.1, "interior div v near -1.5");

  /* The viscosity's alpha and beta: alpha = 0.5, beta = 3 on both handles changes the
   * acceleration of the converging flow, and the device still agrees with float64. */
  static struct out ov, rv, ov2;
  st = progrape_sph_set_viscosity(s, 0.5, 3.0);
  check(st == PROGRAPE_OK, "alpha 0.5, beta 3 on the device");
  st = progrape_sph_set_viscosity(ref, 0.5, 3.0);
  check(st == PROGRAPE_OK, "alpha 0.5, beta 3 in float64");
  st = step(s, x, v, m, u, h, &ov);
  check(st == PROGRAPE_OK, "a step with alpha 0.5, beta 3 on the device");
  st = step(ref, x, v, m, u, h, &rv);
  check(st == PROGRAPE_OK, "a step with alpha 0.5, beta 3 in float64");
  double dav = 0, sav = 0, dch = 0;
  for (int q = 0; q < 3 * N; q++) {
    dav += pow(ov.a[q] - rv.a[q], 2);
    sav += pow(rv.a[q], 2);
    dch += pow(rv.a[q] - r.a[q], 2);
  }
  printf("alpha 0.5, beta 3: a rms rel diff to float64 %.3e; float64 a changed by %.3e rel\n",
         sqrt(dav / sav), sqrt(dch / sa));
  check(sqrt(dav / sav) < 1e-2, "a agrees with float64 at alpha 0.5, beta 3");
  check(sqrt(dch / sa) > 1e-3, "alpha and beta change the acceleration");
  /* Refused: beta = 0 with alpha > 0, NaN, negative; the handle keeps 0.5 and 3. */
  st = progrape_sph_set_viscosity(s, 1.0, 0.0);
  check(st == PROGRAPE_ERR_INPUT && mentions("beta = 0") && mentions("alpha"),
        "beta = 0 with alpha > 0 is refused, naming both");
  st = progrape_sph_set_viscosity(s, NAN, 2.0);
  check(st == PROGRAPE_ERR_INPUT && mentions("finite"), "a NaN alpha is refused");
  st = progrape_sph_set_viscosity(s, 1.0, -2.0);
  check(st == PROGRAPE_ERR_INPUT && mentions("at least 0"), "a negative beta is refused");
  st = progrape_sph_set_viscosity(NULL, 1.0, 2.0);
  check(st == PROGRAPE_ERR_STATE, "a null handle is refused");
  st = step(s, x, v, m, u, h, &ov2);
  check(st == PROGRAPE_OK && memcmp(&ov, &ov2, sizeof ov) == 0,
        "a refused viscosity leaves the handle's alpha and beta");
  /* Back to the default 1 and 2: the first step's bits. */
  st = progrape_sph_set_viscosity(s, 1.0, 2.0);
  check(st == PROGRAPE_OK, "alpha 1, beta 2 again");
  st = step(s, x, v, m, u, h, &ov2);
  check(st == PROGRAPE_OK && memcmp(&o, &ov2, sizeof o) == 0,
        "alpha 1, beta 2 give the default's bits");

  /* Stage 1 alone gives stage 1 of the step, bit for bit. */
  static double rho1[N], nnb1[N];
  st = progrape_sph_density(s, N, x, v, m, u, h, rho1, NULL, NULL, nnb1);
  check(st == PROGRAPE_OK && memcmp(rho1, o.rho, sizeof rho1) == 0 &&
            memcmp(nnb1, o.nnb, sizeof nnb1) == 0,
        "progrape_sph_density equals the step's stage 1");

  /* Error paths: a bad h is refused naming the particle, outputs untouched. */
  static struct out keep;
  memcpy(&keep, &o, sizeof o);
  double hbad = h[17];
  h[17] = -0.25;
  st = step(s, x, v, m, u, h, &o);
  check(st == PROGRAPE_ERR_INPUT, "h <= 0 is refused");
  check(mentions("particle 17") && mentions("h"), "the message names particle 17 and h");
  check(memcmp(&keep, &o, sizeof o) == 0, "nothing is written on error");
  h[17] = hbad;
  double vbad = v[5];
  v[5] = NAN;
  st = step(s, x, v, m, u, h, &o);
  check(st == PROGRAPE_ERR_INPUT && mentions("particle 1"), "a NaN velocity is refused");
  v[5] = vbad;
  st = progrape_sph_step(s, N, NULL, v, m, u, h, o.a, o.dudt, NULL, NULL, NULL, NULL);
  check(st == PROGRAPE_ERR_INPUT && mentions("`x`"), "a null x is refused");
  st = progrape_sph_step(NULL, N, x, v, m, u, h, o.a, o.dudt, NULL, NULL, NULL, NULL);
  check(st == PROGRAPE_ERR_STATE, "a null handle is refused");
  PrograpeSph *t = NULL;
  st = progrape_sph_open("native", 1.0, PROGRAPE_SPH_A, 0, &t);
  check(st == PROGRAPE_ERR_INPUT && t == NULL && mentions("gamma"), "gamma = 1 is refused");
  st = progrape_sph_open("native", 1.4, 7, 0, &t);
  check(st == PROGRAPE_ERR_INPUT && t == NULL && mentions("PROGRAPE_SPH_B"),
        "an unknown algorithm is refused");
  st = progrape_sph_open("native", 1.4, PROGRAPE_SPH_B, 0, &t);
  check(st == PROGRAPE_ERR_INPUT && t == NULL && mentions("n_group"), "n_group = 0 is refused");
  st = progrape_sph_open("mock:2", 1.4, PROGRAPE_SPH_A, 0, &t);
  check(st == PROGRAPE_ERR_DEVICE && t == NULL && mentions("one board"), "mock:2 is refused");

  /* The smoothing lengths adapted to 40 +- 2 neighbours on the device. */
  static double h2[N];
  memcpy(h2, h, sizeof h);
  size_t rounds = 0;
  st = progrape_sph_adapt_h(s, N, x, v, m, u, h2, 40.0, 2.0, 30, &rounds);
  check(st == PROGRAPE_OK && rounds >= 1, "adapt_h converges");
  st = progrape_sph_density(s, N, x, v, m, u, h2, NULL, NULL, NULL, nnb1);
  int in_tol = st == PROGRAPE_OK;
  for (int q = 0; q < N; q++) in_tol &= fabs(nnb1[q] - 40.0) <= 2.0;
  printf("adapt_h: %zu rounds, h[0] %.5f -> %.5f\n", rounds, h[0], h2[0]);
  check(in_tol, "every count within 40 +- 2 after adapt_h");
  memcpy(h2, h, sizeof h);
  st = progrape_sph_adapt_h(s, N, x, v, m, u, h2, 40.0, 0.0, 1, NULL);
  check(st == PROGRAPE_ERR_INPUT && memcmp(h2, h, sizeof h) == 0,
        "adapt_h that cannot converge leaves h as it was");

  check(progrape_sph_close(s) == PROGRAPE_OK, "close");
  check(progrape_sph_close(ref) == PROGRAPE_OK, "close float64");
  check(progrape_sph_close(NULL) == PROGRAPE_OK, "close NULL");
  if (failures) {
    printf("sph: %d FAILED\n", failures);
    return 1;
  }
  printf("sph: all ok\n");
  return 0;
}
