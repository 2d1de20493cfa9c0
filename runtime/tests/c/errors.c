/* The error paths of the C ABI: status codes, progrape_last_error, outputs untouched on
 * failure, and the g5_* calls under PROGRAPE_ON_ERROR=continue. Run by tests/c_abi.rs.
 * Prints "ok" lines; any failed check prints FAIL and exits 1. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gp5util.h"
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

int main(int argc, char **argv) {
  if (argc > 1 && strcmp(argv[1], "g5-exit") == 0) {
    /* Default PROGRAPE_ON_ERROR: this call exits with status 1 and a message. */
    g5_set_n(5); /* not open */
    printf("still running\n");
    return 0;
  }
  PrograpeGravity *g = NULL;
  int st = progrape_gravity_open("gpu", NULL, &g);
  check(st == PROGRAPE_ERR_DEVICE && g == NULL, "a bad device spec is refused");
  check(mentions("unknown device `gpu`") && mentions("mock:K"), "the message lists the specs");

  st = progrape_gravity_open("mock", "no_such_pipeline", &g);
  check(st == PROGRAPE_ERR_PIPELINE && g == NULL, "an unknown pipeline is refused");
  check(mentions("gravity_g5"), "the message names the shipped pipelines");

  st = progrape_gravity_open("mock", NULL, NULL);
  check(st == PROGRAPE_ERR_INPUT, "a null out pointer is refused");

  st = progrape_gravity_open("mock", "gravity_g5", &g);
  check(st == PROGRAPE_OK && g != NULL, "the mock opens");

  double x[4][3] = {{0.1, 0, 0}, {-0.1, 0, 0}, {0, 0.2, 0}, {0, 0, -0.3}};
  double m[4] = {0.01, 0.01, 0.01, 0.01};
  double a[4][3], p[4];
  for (int k = 0; k < 4; k++) { a[k][0] = a[k][1] = a[k][2] = p[k] = 42.0; }

  st = progrape_gravity_forces(g, 4, &x[0][0], NULL, 0.01, &a[0][0], p);
  check(st == PROGRAPE_ERR_INPUT && mentions("no j-particles"), "forces before j are refused");
  check(a[0][0] == 42.0 && p[3] == 42.0, "a failed call writes nothing");

  st = progrape_gravity_set_j(g, 4, NULL, m, NULL);
  check(st == PROGRAPE_ERR_INPUT && mentions("null pointer"), "a null array is refused");

  m[2] = NAN;
  st = progrape_gravity_set_j(g, 4, &x[0][0], m, NULL);
  check(st == PROGRAPE_ERR_INPUT && mentions("j-particle 2"), "a NaN mass names its particle");
  m[2] = 0.01;

  st = progrape_gravity_set_range(g, 1.0, -1.0, 1e-3);
  check(st == PROGRAPE_ERR_INPUT && mentions("xmin < xmax"), "an empty range is refused");
  st = progrape_gravity_set_range(g, -1.0, 1.0, 1e-3);
  check(st == PROGRAPE_OK, "set_range");

  size_t below = 99;
  m[1] = 1e-5;
  st = progrape_gravity_set_j(g, 4, &x[0][0], m, &below);
  check(st == PROGRAPE_OK && below == 1, "a mass below mmin is counted");
  m[1] = 0.01;
  st = progrape_gravity_set_j(g, 4, &x[0][0], m, &below);
  check(st == PROGRAPE_OK && below == 0, "set_j");

  double far[1][3] = {{-0.95, 0, 0}};
  double xj[1][3] = {{0.5, 0, 0}};
  st = progrape_gravity_set_j(g, 1, &xj[0][0], m, NULL);
  st = progrape_gravity_forces(g, 1, &far[0][0], NULL, 0.01, &a[0][0], p);
  check(st == PROGRAPE_ERR_INPUT && mentions("i-particle 0") && mentions("half the range"),
        "a wrapping separation names the particles");
  check(a[0][0] == 42.0, "and writes nothing");

  st = progrape_gravity_set_j(g, 4, &x[0][0], m, NULL);
  st = progrape_gravity_forces(g, 4, &x[0][0], NULL, 0.01, &a[0][0], p);
  check(st == PROGRAPE_OK && a[0][0] < 0 && a[1][0] > 0 && p[0] > 0, "forces");
  size_t npipe = 0, depth = 0;
  check(progrape_gravity_pipelines(g, &npipe) == PROGRAPE_OK && npipe == 64, "64 pipelines");
  check(progrape_gravity_jmem_depth(g, &depth) == PROGRAPE_OK && depth > 0, "j-memory depth");
  check(progrape_gravity_close(g) == PROGRAPE_OK, "close");
  check(progrape_gravity_close(NULL) == PROGRAPE_OK, "close(NULL) is a no-op");
  check(progrape_gravity_set_range(NULL, -1, 1, 1) == PROGRAPE_ERR_STATE, "a null handle");

  /* The g5 calls, with PROGRAPE_ON_ERROR=continue set by the test. */
  g5_run();
  check(mentions("g5_open first"), "g5_run before g5_open reports and returns");
  g5_open();
  g5_open();
  check(mentions("already open"), "a second g5_open is refused");
  g5_set_range(-1.0, 1.0, 1e-3);
  g5_set_xmj(0, 4, x, m);
  g5_set_n(5);
  g5_set_xi(4, x);
  g5_run();
  check(mentions("g5_set_n(5)"), "more j than were set");
  g5_set_n(4);
  g5_set_xmj(-1, 4, x, m);
  check(mentions("adr = -1"), "a negative adr");
  g5_set_eps_to_all(0.01);
  g5_set_xi(4, x);
  g5_run();
  double a5[4][3], p5[4];
  g5_get_force(4, a5, p5);
  check(fabs(a5[0][0] - a[0][0]) == 0.0 && p5[2] == p[2], "g5 forces equal progrape_gravity's");
  g5_get_force(5, a5, p5);
  check(mentions("g5_run computed 4"), "more forces than computed");
  check(g5_get_number_of_pipelines() == 64, "g5_get_number_of_pipelines");
  g5_openMC(3);
  check(mentions("device id 3"), "an id beyond the boards");
  g5_close();
  if (failures) {
    printf("%d FAILED\n", failures);
    return 1;
  }
  printf("all ok\n");
  return 0;
}
