/* gp5util.h: the GRAPE-5 host library calls, as libprogrape provides them.
 *
 * Relink an existing GRAPE-5 code (C or Fortran) against libprogrape unchanged:
 *   cc prog.c $(pkg-config --cflags --libs progrape)
 *
 * Conventions as GRAPE-5: G = 1; a_i = sum_j m_j (x_j - x_i) / (r^2 + eps_i^2)^(3/2);
 * p_i = sum_j m_j / (r^2 + eps_i^2)^(1/2), returned POSITIVE and INCLUDING the self term
 * m_i / eps_i when i is among the j (callers negate it and remove the self term); adr is
 * an offset into the j-memory; any number of i-particles per call (the library splits
 * them over the pipelines and boards). g5_set_eps_to_all and g5_set_eps take eps;
 * g5_set_xei and g5_calculate_force_on_xe take eps^2 per particle. Pipelines without a
 * potential (gravity_lns17, gravity_f32) return p = 0.
 *
 * The range starts at the pipeline's default (gravity_g5: [-1, 1), mmin 0.01): call
 * g5_set_range(xmin, xmax, mmin) so that every separation stays under (xmax - xmin) / 2
 * and mmin is at most the lightest mass (2^-14 of it keeps the accumulator's resolution).
 *
 * Environment:
 *   PROGRAPE_DEVICE    the device: auto (a Bioler-3 if one opens, else the mock board),
 *                      mock, mock:K (K boards), vfio:0000:03:00.0, emulator, native.
 *   PROGRAPE_BITSTREAM the gravity pipeline: gravity_g5 (default), gravity_lns17,
 *                      gravity_f32, or the path of a .pgb container.
 *   PROGRAPE_ON_ERROR  what a failing call does. These calls return void and have no
 *                      error channel: by default a failure prints a message to stderr
 *                      and exits with status 1 (a simulation must not go on with stale
 *                      forces). "continue": print, return, and keep the message for
 *                      progrape_last_error() (progrape.h); outputs are then not written.
 *
 * Devices: g5_open() opens all boards of PROGRAPE_DEVICE as one device; the ...MC calls
 * address board devid alone (0 .. g5_get_number_of_boards() - 1) after g5_openMC(devid).
 *
 * Fortran: every call has a lower-case alias with a trailing underscore taking its
 * arguments by reference (g5_open_, g5_set_range_, g5_set_xmj_, g5_openmc_, ...).
 */
#ifndef GP5UTIL_H
#define GP5UTIL_H

#ifdef __cplusplus
extern "C" {
#endif

void g5_open(void);
void g5_close(void);
void g5_set_range(double xmin, double xmax, double mmin);
void g5_set_eps_to_all(double eps);
void g5_set_eps(int ni, double *eps);
void g5_set_xmj(int adr, int nj, double (*xj)[3], double *mj);
void g5_set_n(int nj);
void g5_set_xi(int ni, double (*xi)[3]);
void g5_set_xei(int ni, double (*xi)[3], double *eps2);
void g5_run(void);
void g5_get_force(int ni, double (*a)[3], double *p);
void g5_calculate_force_on_x(double (*x)[3], double (*a)[3], double *p, int ni);
void g5_calculate_force_on_xe(double (*x)[3], double *eps2, double (*a)[3], double *p, int ni);
int g5_get_number_of_pipelines(void);
int g5_get_jmemsize(void);
int g5_get_number_of_boards(void);

void g5_openMC(int devid);
void g5_closeMC(int devid);
void g5_set_rangeMC(int devid, double xmin, double xmax, double mmin);
void g5_set_eps_to_allMC(int devid, double eps);
void g5_set_xmjMC(int devid, int adr, int nj, double (*xj)[3], double *mj);
void g5_set_nMC(int devid, int nj);
void g5_set_xiMC(int devid, int ni, double (*xi)[3]);
void g5_set_xeiMC(int devid, int ni, double (*xi)[3], double *eps2);
void g5_runMC(int devid);
void g5_get_forceMC(int devid, int ni, double (*a)[3], double *p);
void g5_calculate_force_on_xMC(int devid, double (*x)[3], double (*a)[3], double *p, int ni);
void g5_calculate_force_on_xeMC(int devid, double (*x)[3], double *eps2, double (*a)[3], double *p, int ni);
int g5_get_number_of_pipelinesMC(int devid);
int g5_get_jmemsizeMC(int devid);

#ifdef __cplusplus
}
#endif

#endif /* GP5UTIL_H */
