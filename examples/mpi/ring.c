/* GRAPE clusters as they ran: MPI ranks each drive their own board and pass the
 * j-particles round a ring (each rank computes the forces on its own block of i-particles
 * from every block of j in turn).
 *
 *   mpicc examples/mpi/ring.c $(pkg-config --cflags --libs progrape) -lm -o ring
 *   PROGRAPE_DEVICE=mock mpirun -np 2 ./ring N P OUT     (P = the number of ranks)
 *   PROGRAPE_DEVICE=mock ./ring N P OUT1                 (one process doing the P blocks)
 *   cmp OUT OUT1                                         (bit for bit the same)
 *
 * Rank r owns particles [r N / P, (r + 1) N / P); at step k it holds the j block of rank
 * (r - k) mod P, computes the forces of that block on its i-particles with the g5 calls,
 * adds them in double precision, and passes the block to rank r + 1. One process run with
 * the same P does the blocks in the same order, so the sums are the same bits. Rank 0
 * writes the accelerations and potentials of all N particles to OUT (binary doubles) and
 * prints the total energy. */
#include <math.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gp5util.h"

static unsigned long long rng_state = 88172645463325252ULL;

static double uniform(void) {
  rng_state ^= rng_state << 13;
  rng_state ^= rng_state >> 7;
  rng_state ^= rng_state << 17;
  return (double)(rng_state >> 11) / 9007199254740992.0;
}

/* N particles of a Plummer sphere (positions only matter here), in N-body units. */
static void plummer(int n, double *x, double *m) {
  const double scale = 3.0 * M_PI / 16.0;
  for (int i = 0; i < n; i++) {
    double r;
    do {
      r = 1.0 / sqrt(pow(uniform() * 0.999999 + 1e-9, -2.0 / 3.0) - 1.0);
    } while (r > 10.0);
    double z = 2.0 * uniform() - 1.0, phi = 2.0 * M_PI * uniform(), s = sqrt(1.0 - z * z);
    x[3 * i] = r * scale * s * cos(phi);
    x[3 * i + 1] = r * scale * s * sin(phi);
    x[3 * i + 2] = r * scale * z;
    m[i] = 1.0 / n;
  }
}

static int lo(int b, int n, int p) { return (int)((long long)b * n / p); }

/* The forces of j block `jb` on the i block `ib`, added to a and pot. */
static void add_block(const double *x, const double *m, int n, int p, int ib, int jb,
                      const double *xj, const double *mj, double *a, double *pot,
                      double *ta, double *tp) {
  int i0 = lo(ib, n, p), ni = lo(ib + 1, n, p) - i0;
  int nj = lo(jb + 1, n, p) - lo(jb, n, p);
  (void)m;
  g5_set_xmj(0, nj, (double(*)[3])xj, (double *)mj);
  g5_set_n(nj);
  g5_calculate_force_on_x((double(*)[3])(x + 3 * i0), (double(*)[3])ta, tp, ni);
  for (int k = 0; k < ni; k++) {
    for (int e = 0; e < 3; e++) a[3 * k + e] += ta[3 * k + e];
    pot[k] += tp[k];
  }
}

int main(int argc, char **argv) {
  MPI_Init(&argc, &argv);
  int rank, size;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  int n = argc > 1 ? atoi(argv[1]) : 1024;
  int p = argc > 2 ? atoi(argv[2]) : size;
  const char *out = argc > 3 ? argv[3] : NULL;
  if (n < 2 || p < 1 || (size != 1 && size != p) || n < p) {
    if (rank == 0) fprintf(stderr, "usage: %s N P [OUT]: P blocks, run on P ranks or on 1\n", argv[0]);
    MPI_Finalize();
    return 2;
  }
  const double eps = 1.0 / 64.0;
  double *x = malloc(sizeof(double) * 3 * n), *m = malloc(sizeof(double) * n);
  int maxb = n / p + 1;
  double *xj = malloc(sizeof(double) * 3 * maxb), *mj = malloc(sizeof(double) * maxb);
  double *ta = malloc(sizeof(double) * 3 * maxb), *tp = malloc(sizeof(double) * maxb);
  double *a = calloc(3 * (size_t)n, sizeof(double)), *pot = calloc(n, sizeof(double));
  plummer(n, x, m); /* every rank draws the same set */
  double rmax = 0.0;
  for (int i = 0; i < 3 * n; i++) rmax = fmax(rmax, fabs(x[i]));

  g5_open(); /* this rank's own board */
  g5_set_range(-4.0 * rmax, 4.0 * rmax, m[0] / 16384.0);
  g5_set_eps_to_all(eps);

  /* The blocks this process computes: its own (P ranks), or all of them (one process). */
  for (int ib = (size == 1 ? 0 : rank); ib < (size == 1 ? p : rank + 1); ib++) {
    int i0 = lo(ib, n, p);
    int jb = ib;
    memcpy(xj, x + 3 * lo(jb, n, p), sizeof(double) * 3 * (lo(jb + 1, n, p) - lo(jb, n, p)));
    memcpy(mj, m + lo(jb, n, p), sizeof(double) * (lo(jb + 1, n, p) - lo(jb, n, p)));
    for (int k = 0; k < p; k++) {
      add_block(x, m, n, p, ib, jb, xj, mj, a + 3 * i0, pot + i0, ta, tp);
      int next = (jb - 1 + p) % p;
      if (size > 1) {
        /* Pass the block on round the ring: send ours to rank + 1, receive rank - 1's. */
        int to = (rank + 1) % size, from = (rank - 1 + size) % size;
        MPI_Sendrecv_replace(xj, 3 * maxb, MPI_DOUBLE, to, 0, from, 0, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        MPI_Sendrecv_replace(mj, maxb, MPI_DOUBLE, to, 1, from, 1, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      } else {
        int j0 = lo(next, n, p), nj = lo(next + 1, n, p) - j0;
        memcpy(xj, x + 3 * j0, sizeof(double) * 3 * nj);
        memcpy(mj, m + j0, sizeof(double) * nj);
      }
      jb = next;
    }
  }
  g5_close();

  /* Gather the blocks at rank 0. */
  if (size > 1) {
    int *cnt = malloc(sizeof(int) * size), *dsp = malloc(sizeof(int) * size);
    for (int r = 0; r < size; r++) {
      cnt[r] = lo(r + 1, n, p) - lo(r, n, p);
      dsp[r] = lo(r, n, p);
    }
    int mine = cnt[rank], at = dsp[rank];
    double *ga = malloc(sizeof(double) * 3 * n);
    int *c3 = malloc(sizeof(int) * size), *d3 = malloc(sizeof(int) * size);
    for (int r = 0; r < size; r++) { c3[r] = 3 * cnt[r]; d3[r] = 3 * dsp[r]; }
    MPI_Gatherv(a + 3 * at, 3 * mine, MPI_DOUBLE, ga, c3, d3, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    double *gp = malloc(sizeof(double) * n);
    MPI_Gatherv(pot + at, mine, MPI_DOUBLE, gp, cnt, dsp, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    memcpy(a, ga, sizeof(double) * 3 * n);
    memcpy(pot, gp, sizeof(double) * n);
    free(ga); free(gp); free(c3); free(d3); free(cnt); free(dsp);
  }
  if (rank == 0) {
    double ep = 0.0;
    for (int i = 0; i < n; i++) ep -= 0.5 * m[i] * (pot[i] - m[i] / eps);
    printf("ring: N = %d in %d blocks on %d process(es); potential energy %.12f\n", n, p, size, ep);
    if (out) {
      FILE *f = fopen(out, "wb");
      if (!f || fwrite(a, sizeof(double), 3 * (size_t)n, f) != 3 * (size_t)n ||
          fwrite(pot, sizeof(double), n, f) != (size_t)n || fclose(f) != 0) {
        fprintf(stderr, "ring: cannot write %s\n", out);
        MPI_Abort(MPI_COMM_WORLD, 1);
      }
    }
  }
  free(x); free(m); free(xj); free(mj); free(ta); free(tp); free(a); free(pot);
  MPI_Finalize();
  return 0;
}
