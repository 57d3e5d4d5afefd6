/* heli-sym closed-loop driver: the adaptive loop around the generated ROS34PW2 step.
   Step-size control with the embedded order-2 solution (max-norm, err <= 1 accepted),
   landing exactly on the reference's breakpoints, thinned logging, divergence checks; and
   the passes over the weights, which the generated step leaves to it: the stages' Kronecker
   factors (from their Gaussians), the weights' error (from the factors, no W read), the
   weights contracted over the networks' time inputs at the step's later stage times, and on
   acceptance the in-place update fused with the next step's contractions
   (docs/integration.md). */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__)
#include <xmmintrin.h>
/* Flush subnormals to zero inside the integration: products of tiny Gaussians (exp(-x^2)
   far from a centre) otherwise become subnormal numbers that cost ~100x per operation.
   The caller's floating-point mode is restored on return. */
#define HELI_FTZ_ON(saved) do { saved = _mm_getcsr(); _mm_setcsr(saved | 0x8040); } while (0)
#define HELI_FTZ_OFF(saved) _mm_setcsr(saved)
#else
#define HELI_FTZ_ON(saved) do { saved = 0; } while (0)
#define HELI_FTZ_OFF(saved) do { (void)saved; } while (0)
#endif
#include "closed_loop.h"
#include "driver.h"

#define HELI_WORK_(f) f##_work
#define HELI_WORK(f) HELI_WORK_(f)

/* The weights during an integration, in the layout of codegen.layout: network n's W as a
   HELI_ST<n> x HELI_NO<n> matrix (HELI_NI<n> rows and zero padding, a column per node of A's
   inputs: the network's extra inputs, then its time inputs) in blocks of 16 rows (the last of
   8 where HELI_ST<n>, a multiple of 8, is not one of 16), each block's columns consecutive
   (HELI_W(n, i, c)), 64-byte aligned; the passes over W, a block at a time across the columns,
   read it in order. heli_advance copies them in from x and back out at its end (x holds them
   in node order, first input slowest). */
#define HELI_NP1 ((size_t)HELI_NO1 * HELI_ST1)
#define HELI_NP2 ((size_t)HELI_NO2 * HELI_ST2)
#define HELI_NOMAX (HELI_NO1 > HELI_NO2 ? HELI_NO1 : HELI_NO2)
#define HELI_NPHIMAX (HELI_NPHI1 > HELI_NPHI2 ? HELI_NPHI1 : HELI_NPHI2)
#define HELI_NRMAX (HELI_NR1 > HELI_NR2 ? HELI_NR1 : HELI_NR2)
/* the aligned pool: the weights, two sets of a step's B factors per network (4 columns of
   stride HELI_ST<n>, padding zero) and W contracted over the time inputs at the stage times
   1..3 (3 nx such columns) */
#define HELI_POOL \
  (HELI_NP1 + HELI_NP2 + (8 + 3 * HELI_NX1) * (size_t)HELI_ST1 + (8 + 3 * HELI_NX2) * (size_t)HELI_ST2 + 8)
static const int g_no[2] = {HELI_NO1, HELI_NO2}, g_st[2] = {HELI_ST1, HELI_ST2}, g_ni[2] = {HELI_NI1, HELI_NI2};
static const int g_nx[2] = {HELI_NX1, HELI_NX2}, g_nr[2] = {HELI_NR1, HELI_NR2};
static const int g_nphi[2] = {HELI_NPHI1, HELI_NPHI2}, g_nn[2] = {HELI_N1, HELI_N2}, g_d[2] = {HELI_D1, HELI_D2};
/* the offset of row i, column c of network n's W (codegen.positions) */
#define HELI_HB(n, b) (g_st[n] - 16 * (b) < 16 ? g_st[n] - 16 * (b) : 16)  /* rows of block b */
#define HELI_W(n, i, c) ((size_t)((i) / 16) * 16 * g_no[n] + (size_t)HELI_HB(n, (i) / 16) * (c) + (i) % 16)
/* what the kernels rely on (a negative array size stops the compilation otherwise): whole
   blocks of 16 rows and at most a last one of 8, and A's columns = the time nodes within each
   node of its extra inputs */
typedef char heli_check_layout[(HELI_ST1 % 8 == 0 && HELI_ST2 % 8 == 0 && HELI_NO1 == HELI_NX1 * HELI_NR1 &&
                                HELI_NO2 == HELI_NX2 * HELI_NR2) ? 1 : -1];

/* The weights of a step (per network, W an st x no matrix in the blocked layout above):
   W_new = c0 W + sum_k c_{1+k} A[o,k] B[i,k] and error estimate
   e = c5 W + sum_k c_{6+k} A[o,k] B[i,k], from the generated step's coefficients c[10] and the
   Kronecker factors A (no x 4), B (4 columns of stride st) of the four stage regressors
   (column 0 from call_fac at the step's start point, 1..3 from stage_factors). */
typedef struct {
  double c[10];
  double *A, *B;
  int no, ni, st;  /* st: ni rounded up to 8 rows (codegen.padded), B's column stride */
  double g[10];    /* B^T B: g00 g01 g02 g03 g11 g12 g13 g22 g23 g33 (gram_from_phi) */
} heli_wstep;

struct heli_work {
  /* one work area large enough for every generated function (arg/res are scratch too) */
  double *w;
  casadi_int *iw;
  const double **arg;
  double **res;
  double *pool;            /* HELI_POOL doubles, of which wp, fb, P are 64-byte aligned parts */
  uint32_t *pos[2];        /* each node's offset in its network's layout (node_positions) */
  double *wp[2];           /* the weights in their blocked layout */
  /* a step uses one set of factors; the next step's stage-0 factors go to column 0 of the
     other, while the update still reads the step's (accept), and the sets swap */
  double *fb[2][2], *P[2];
  double fa[2][2][4 * HELI_NOMAX];
  /* the Gaussians of the stages 1..3 of a step, from which the driver forms their factors */
  double phi[2][3 * HELI_NPHIMAX];
  /* stage 0's Gaussians (network 1's, then network 2's) and switching values at (t, x), formed
     once per accepted step (call_fac) and taken by every attempt from there */
  double phi0[HELI_NPHI1 + HELI_NPHI2], sw0[2];
  /* the stage times 1..3 the contractions P were formed for, their reference values and the
     networks' time factors there (heli_stagefac) */
  double r0[HELI_N_REF], rs[HELI_N_REF * 3], R[2][HELI_NRMAX * 3], pre_t, pre_h;
  int pre_ok;
  /* scratch of eps_max and weight_apply (per column of A) */
  double q[HELI_NOMAX], ca[HELI_NOMAX][4], ee[HELI_NOMAX][4];
  heli_wstep w1, w2;
  /* how often the driver formed stage 0's reference itself, contracted the weights in a pass
     of their own, and scanned W for the weights' error (heli_driver_counts, for tests) */
  long long count_ref, count_pre, count_scan;
};

void heli_driver_counts(const heli_work *w, long long *out) {
  out[0] = w->count_ref; out[1] = w->count_pre; out[2] = w->count_scan;
}

/* Canonical node k (x's order, first input slowest) with digits d_j <-> row sum_j d_j sb_j,
   column sum_j d_j sa_j of the layout (codegen.layout, node_order): node_positions tabulates
   each node's offset once per workspace (an odometer over the digits, the row and column
   advanced by the strides), weights_copy moves the weights by the table. */
static const int g_cen1[HELI_D1] = HELI_CEN1, g_cen2[HELI_D2] = HELI_CEN2;
static const int g_sa1[HELI_D1] = HELI_SA1, g_sa2[HELI_D2] = HELI_SA2;
static const int g_sb1[HELI_D1] = HELI_SB1, g_sb2[HELI_D2] = HELI_SB2;
static const int *const g_cen[2] = {g_cen1, g_cen2}, *const g_sa[2] = {g_sa1, g_sa2}, *const g_sb[2] = {g_sb1, g_sb2};

static void node_positions(int n, uint32_t *pos) {
  const int m = g_d[n], *cen = g_cen[n], *sa = g_sa[n], *sb = g_sb[n];
  int digit[HELI_D1 > HELI_D2 ? HELI_D1 : HELI_D2] = {0};
  int row = 0, col = 0, j, k;
  for (k = 0; k < g_nn[n]; k++) {
    pos[k] = (uint32_t)HELI_W(n, row, col);
    for (j = m - 1; j >= 0; j--) {  /* the next node: the last digit fastest */
      if (++digit[j] < cen[j]) { row += sb[j]; col += sa[j]; break; }
      digit[j] = 0;
      row -= (cen[j] - 1) * sb[j];
      col -= (cen[j] - 1) * sa[j];
    }
  }
}

/* x's weights (node order) into the layout (in) or back (out), by the position table. */
static void weights_copy(const heli_work *w, int n, double *lay, double *canon, int in) {
  const uint32_t *restrict pos = w->pos[n];
  const int nn = g_nn[n];
  int k;
  if (in) for (k = 0; k < nn; k++) lay[pos[k]] = canon[k];
  else for (k = 0; k < nn; k++) canon[k] = lay[pos[k]];
}

static void weights_in(heli_work *w, const double *x) {
  memset(w->wp[0], 0, (HELI_NP1 + HELI_NP2) * sizeof(double));  /* the padding too */
  weights_copy(w, 0, w->wp[0], (double *)x + HELI_N_XP, 1);
  weights_copy(w, 1, w->wp[1], (double *)x + HELI_N_XP + HELI_N1, 1);
  w->pre_ok = 0;
}

static void weights_out(heli_work *w, double *x) {
  weights_copy(w, 0, w->wp[0], x + HELI_N_XP, 0);
  weights_copy(w, 1, w->wp[1], x + HELI_N_XP + HELI_N1, 0);
}

heli_work *heli_work_new(void) {
  casadi_int a, r, i, ww;
  size_t need_w = 0, need_iw = 0, need_arg = 0, need_res = 0;
  int (*work[15])(casadi_int *, casadi_int *, casadi_int *, casadi_int *) = {
      heli_step_work, heli_rhs_work, heli_aux_work, heli_fac1_work, heli_fac2_work, heli_stagefac_work,
      heli_ref_work, HELI_WORK(HELI_CONTRACT1), HELI_WORK(HELI_CONTRACT2), HELI_WORK(HELI_GAUSS1),
      HELI_WORK(HELI_GAUSS2), HELI_WORK(HELI_FACTORS1), HELI_WORK(HELI_FACTORS2), HELI_WORK(HELI_SWITCH1),
      HELI_WORK(HELI_SWITCH2)};
  int k;
  heli_work *w = (heli_work *)calloc(1, sizeof(heli_work));
  if (!w) return NULL;
  for (k = 0; k < 15; k++) {
    work[k](&a, &r, &i, &ww);
    if ((size_t)a > need_arg) need_arg = (size_t)a;
    if ((size_t)r > need_res) need_res = (size_t)r;
    if ((size_t)i > need_iw) need_iw = (size_t)i;
    if ((size_t)ww > need_w) need_w = (size_t)ww;
  }
  w->w = (double *)malloc((need_w + 1) * sizeof(double));
  w->iw = (casadi_int *)malloc((need_iw + 1) * sizeof(casadi_int));
  w->arg = (const double **)malloc((need_arg + 1) * sizeof(double *));
  w->res = (double **)malloc((need_res + 1) * sizeof(double *));
  w->pool = (double *)calloc(HELI_POOL, sizeof(double));
  w->pos[0] = (uint32_t *)malloc((size_t)HELI_N1 * sizeof(uint32_t));
  w->pos[1] = (uint32_t *)malloc((size_t)HELI_N2 * sizeof(uint32_t));
  if (!w->w || !w->iw || !w->arg || !w->res || !w->pool || !w->pos[0] || !w->pos[1]) {
    heli_work_free(w);
    return NULL;
  }
  /* every part a multiple of 8 doubles long: all 64-byte aligned */
  w->wp[0] = (double *)(((uintptr_t)w->pool + 63) & ~(uintptr_t)63);
  w->wp[1] = w->wp[0] + HELI_NP1;
  w->fb[0][0] = w->wp[1] + HELI_NP2;
  w->fb[0][1] = w->fb[0][0] + 4 * (size_t)HELI_ST1;
  w->fb[1][0] = w->fb[0][1] + 4 * (size_t)HELI_ST1;
  w->fb[1][1] = w->fb[1][0] + 4 * (size_t)HELI_ST2;
  w->P[0] = w->fb[1][1] + 4 * (size_t)HELI_ST2;
  w->P[1] = w->P[0] + 3 * HELI_NX1 * (size_t)HELI_ST1;
  node_positions(0, w->pos[0]);
  node_positions(1, w->pos[1]);
  w->w1.no = HELI_NO1; w->w1.ni = HELI_NI1; w->w1.st = HELI_ST1;
  w->w2.no = HELI_NO2; w->w2.ni = HELI_NI2; w->w2.st = HELI_ST2;
  return w;
}

void heli_work_free(heli_work *w) {
  if (!w) return;
  free(w->w); free(w->iw); free(w->arg); free(w->res); free(w->pool); free(w->pos[0]); free(w->pos[1]);
  free(w);
}

long long heli_n_state(void) { return HELI_N_STATE; }

const char *heli_spec_tag(void) { return HELI_SPEC_TAG; }

void heli_sizes(long long *out) {
  out[0] = HELI_N_STATE; out[1] = HELI_N_XP; out[2] = HELI_N1; out[3] = HELI_N2; out[4] = HELI_D1;
  out[5] = HELI_D2; out[6] = HELI_N_PP; out[7] = HELI_N_PC; out[8] = HELI_N_AUX; out[9] = HELI_N_REF;
}

/* G = B^T B of a step's four stage factors B_k = (x)_d phi_k,d over B's inputs d, from the
   Gaussians: B_k^T B_l = prod_d phi_k,d^T phi_l,d (a few products an input, where a pass over
   B costs ni rows; HELI_BGRAM<n> in closed_loop.h, straight-line). phi[k]: stage k's Gaussians
   of network n (HELI_NPHI<n>). */
static void gram_from_phi(int n, const double *const phi[4], double *G) {
  int k, l, m = 0;
  for (k = 0; k < 4; k++)
    for (l = k; l < 4; l++) {
      const double *a = phi[k], *b = phi[l];
      G[m++] = n == 0 ? HELI_BGRAM1(a, b) : HELI_BGRAM2(a, b);
    }
}

/* G = B^T B by a pass over B's columns (4 of stride st): the tests' eps_max, whose B is any
   ni x 4 matrix. */
static void gram_of_columns(const double *restrict B, int ni, int st, double *G) {
  double g00 = 0, g01 = 0, g02 = 0, g03 = 0, g11 = 0, g12 = 0, g13 = 0, g22 = 0, g23 = 0, g33 = 0;
  int i;
#pragma omp simd reduction(+ : g00, g01, g02, g03, g11, g12, g13, g22, g23, g33)
  for (i = 0; i < ni; i++) {
    const double b0 = B[i], b1 = B[i + st], b2 = B[i + 2 * st], b3 = B[i + 3 * st];
    g00 += b0 * b0; g01 += b0 * b1; g02 += b0 * b2; g03 += b0 * b3; g11 += b1 * b1;
    g12 += b1 * b2; g13 += b1 * b3; g22 += b2 * b2; g23 += b2 * b3; g33 += b3 * b3;
  }
  G[0] = g00; G[1] = g01; G[2] = g02; G[3] = g03; G[4] = g11;
  G[5] = g12; G[6] = g13; G[7] = g22; G[8] = g23; G[9] = g33;
}

/* max |a| (NaN-free input). "omp simd" lets the max reduction vectorize (with -fopenmp-simd;
   elsewhere the pragma is ignored and the loop is plain C). */
static double absmax(const double *a, int n) {
  double m = 0.0;
  int i;
#pragma omp simd reduction(max : m)
  for (i = 0; i < n; i++) m = fabs(a[i]) > m ? fabs(a[i]) : m;
  return m;
}

/* max over nodes of |c5 w + eps|, eps the rank-4 part of the error, by a full scan (the case
   where the W term matters), a block of rows at a time (vectorized; the padding rows are
   zero in W and B). */
static double error_max_with_w(const heli_wstep *s, const double *W) {
  const double *c = s->c, *A = s->A, *restrict B = s->B;
  const int no = s->no, st = s->st;
  const double c5 = c[5];
  double m = 0.0;
  int o, i, b;
  for (b = 0; b < st; b += 16) {
    const int hb = st - b < 16 ? st - b : 16;
    for (o = 0; o < no; o++) {
      const double b0 = c[6] * A[o], b1 = c[7] * A[o + no], b2 = c[8] * A[o + 2 * no], b3 = c[9] * A[o + 3 * no];
      const double *restrict w = W + (size_t)b * no + (size_t)hb * o, *restrict bb = B + b;
#pragma omp simd reduction(max : m)
      for (i = 0; i < hb; i++) {
        double e = fabs(c5 * w[i] + b0 * bb[i] + b1 * bb[i + st] + b2 * bb[i + 2 * st] + b3 * bb[i + 3 * st]);
        m = e > m ? e : m;
      }
    }
  }
  return m;
}

/* max over nodes i of row o of |eps| = |sum_k b_k B[i,k]| (vectorized). */
static double row_max(const double *restrict B, const double *b, int ni, int st) {
  const double b0 = b[0], b1 = b[1], b2 = b[2], b3 = b[3];
  double r = 0.0;
  int i;
#pragma omp simd reduction(max : r)
  for (i = 0; i < ni; i++) {
    double e = fabs(b0 * B[i] + b1 * B[i + st] + b2 * B[i + 2 * st] + b3 * B[i + 3 * st]);
    r = e > r ? e : r;
  }
  return r;
}

/* max over nodes of |eps|, eps = the rank-4 part of the weights' error, by bounds: a row's
   max |eps| is at most its 2-norm, sqrt(b^T G b) with G = B^T B (4 x 4, s->g) and b = c_{6..9} A[o,:]
   (plus a rounding margin, since the stages nearly cancel: 1e-13 (sum_k |b_k| |B_k|)^2), so only
   rows whose 2-norm exceeds the largest max found so far are scanned, the row with the largest
   2-norm first. The squared
   norms of all rows are formed in one vectorized loop, and compared squared (no sqrt). If all
   bounds are below floor_ (the caller wants max(floor_, max |eps|)), the largest bound is
   returned without a scan. */
static double eps_max(double *restrict q, const heli_wstep *s, double floor_) {
  const double *c = s->c, *restrict A = s->A, *restrict B = s->B;
  const int no = s->no, ni = s->ni, st = s->st;
  double best = -1.0, emax, e2, nan_check = 0.0;
  double g00 = s->g[0], g01 = s->g[1], g02 = s->g[2], g03 = s->g[3], g11 = s->g[4], g12 = s->g[5],
         g13 = s->g[6], g22 = s->g[7], g23 = s->g[8], g33 = s->g[9];
  /* the rounding margin below: 1e-13 covers G from the Gaussians (a product of a few short
     dots) and a sum of up to ~400 products; a longer sum (gram_of_columns) gets its share */
  const double margin = 2.3e-16 * (ni + 64) > 1e-13 ? 2.3e-16 * (ni + 64) : 1e-13;
  int o, k, obest = 0;
  {
    const double c6 = c[6], c7 = c[7], c8 = c[8], c9 = c[9];
    /* |B_k| (2-norms): sum_i |B_ik B_il| <= |B_k| |B_l| bounds the rounding of G and q2 */
    const double n0 = sqrt(g00), n1 = sqrt(g11), n2 = sqrt(g22), n3 = sqrt(g33);
    g01 *= 2; g02 *= 2; g03 *= 2; g12 *= 2; g13 *= 2; g23 *= 2;
#pragma omp simd reduction(+ : nan_check)
    for (o = 0; o < no; o++) {
      const double b0 = c6 * A[o], b1 = c7 * A[o + no], b2 = c8 * A[o + 2 * no], b3 = c9 * A[o + 3 * no];
      const double q2 = g00 * b0 * b0 + g11 * b1 * b1 + g22 * b2 * b2 + g33 * b3 * b3 + g01 * b0 * b1 +
                        g02 * b0 * b2 + g03 * b0 * b3 + g12 * b1 * b2 + g13 * b1 * b3 + g23 * b2 * b3;
      const double qa = fabs(b0) * n0 + fabs(b1) * n1 + fabs(b2) * n2 + fabs(b3) * n3;
      /* margin qa^2 >= the rounding error of G and of this 16-term sum */
      q[o] = (q2 + margin * qa * qa) * (1.0 + 1e-13);
      nan_check += q[o];
    }
  }
  if (nan_check != nan_check) return nan_check;
  /* the row with the largest bound: the max by a vectorized reduction, then its index */
#pragma omp simd reduction(max : best)
  for (o = 0; o < no; o++) best = q[o] > best ? q[o] : best;
  /* every row's bound is below floor_ (the plant's error): that bound is the answer, since
     the caller only needs max(floor_, the max) */
  if (best <= floor_ * floor_) return sqrt(best);
  while (obest < no - 1 && q[obest] != best) obest++;
  {
    double b[4];
    for (k = 0; k < 4; k++) b[k] = c[6 + k] * A[obest + k * no];
    emax = row_max(B, b, ni, st);
  }
  e2 = emax * emax;
  for (o = 0; o < no; o++) {
    double b[4], r;
    if (q[o] <= e2 || o == obest) continue;
    for (k = 0; k < 4; k++) b[k] = c[6 + k] * A[o + k * no];
    r = row_max(B, b, ni, st);
    if (r > emax) { emax = r; e2 = emax * emax; }
  }
  return emax;
}

/* eps_max for tests: c[10] as from the step, A no x 4, B ni x 4 (column-major). */
double heli_eps_max(heli_work *w, const double *c, const double *A, const double *B, int no, int ni) {
  heli_wstep s;
  int k;
  for (k = 0; k < 10; k++) s.c[k] = c[k];
  s.A = (double *)A; s.B = (double *)B; s.no = no; s.ni = ni; s.st = ni;
  if (no > HELI_NOMAX) return -1.0;
  gram_of_columns(B, ni, ni, s.g);
  return eps_max(w->q, &s, 0.0);
}

/* gram_from_phi for tests: network n (0, 1), phi the four stages' Gaussians (HELI_NPHI<n> each,
   stage after stage), G[10] as in heli_wstep. */
void heli_bgram_net(int n, const double *phi, double *G) {
  const int d = g_nphi[n];
  const double *const p[4] = {phi, phi + d, phi + 2 * d, phi + 3 * d};
  gram_from_phi(n, p, G);
}

/* error_max_with_w for tests: network n (0, 1), c[10] as from the step, A no x 4 and B ni x 4
   (column-major), W in node order as in x (copied into the layout first). */
double heli_error_scan_net(heli_work *w, int n, const double *c, const double *A, const double *B, const double *W) {
  heli_wstep s;
  int k, i;
  s.no = g_no[n]; s.ni = g_ni[n]; s.st = g_st[n];
  for (k = 0; k < 10; k++) s.c[k] = c[k];
  s.A = (double *)A; s.B = w->fb[n][1];
  memset(s.B, 0, 4 * (size_t)s.st * sizeof(double));
  for (k = 0; k < 4; k++)
    for (i = 0; i < s.ni; i++) s.B[k * s.st + i] = B[k * s.ni + i];
  weights_copy(w, n, w->wp[n], (double *)W, 1);
  w->pre_ok = 0;
  return error_max_with_w(&s, w->wp[n]);
}

/* max(m, max over nodes of |e| / atmin), NaN if m is NaN: the weights are controlled in absolute
   terms (docs/integration.md: |W| <= max_abs_w, so rtol |W| would stay below atol_w anyway).
   e = c5 W + eps, where eps, the rank-4 part, needs no W, and |c5 W| <= |c5| wmax: c5 comes from
   the weights' slow linear decay (4e-17 at h = 10 ms by default), so W is read only if that
   bound could change the result by more than 1e-12 relative. */
static double weight_error(heli_work *w, const heli_wstep *s, const double *W, double atmin, double wmax, double m) {
  const double bw = fabs(s->c[5]) * wmax;
  double emax;
  if (m != m) return m;
  emax = eps_max(w->q, s, m * atmin);
  if (emax != emax) return emax;
  if (!(bw <= 1e-12 * (emax > m * atmin ? emax : m * atmin))) {
    w->count_scan++;
    emax = error_max_with_w(s, W);
  }
  emax /= atmin;
  if (emax != emax) return emax;
  return emax > m ? emax : m;
}

/* Vectors of doubles (GNU C vector extension, gcc and clang) as wide as the target's registers:
   the kernels below block the weights by registers, which gcc does not do for plain loops here.
   A block is 16 rows, HELI_NV vectors (the last may be 8 rows). may_alias: they are read and
   written through pointers into double arrays. */
#if defined(__AVX512F__)
#define HELI_VL 8
#elif defined(__AVX__)
#define HELI_VL 4
#else
#define HELI_VL 2
#endif
#define HELI_NV (16 / HELI_VL)
typedef double heli_vd __attribute__((vector_size(8 * HELI_VL), may_alias));

/* A block's kernel, inlined with nq constant: HELI_NV vectors (16 rows) or half of them (the
   last block of 8 rows). */
#define HELI_BLOCK static inline __attribute__((always_inline))

/* precontract on one block: nq vectors of rows from n0, the block's columns nq HELI_VL doubles
   apart from Wb. */
HELI_BLOCK void precontract_block(const int nq, const double *Wb, const double *R, double *P, int n0, int nx,
                                  int nr, int st, int sx) {
  int x, r, q;
  for (x = 0; x < nx; x++) {
    heli_vd p0[HELI_NV], p1[HELI_NV], p2[HELI_NV];
    heli_vd *o = (heli_vd *)(P + (size_t)x * st + n0);
    for (q = 0; q < nq; q++) p0[q] = p1[q] = p2[q] = (heli_vd){0};
    for (r = 0; r < nr; r++) {
      const heli_vd *w = (const heli_vd *)(Wb + (size_t)nq * HELI_VL * (x * nr + r));
      const double e0 = R[r], e1 = R[r + nr], e2 = R[r + 2 * nr];
      for (q = 0; q < nq; q++) { p0[q] += e0 * w[q]; p1[q] += e1 * w[q]; p2[q] += e2 * w[q]; }
    }
    for (q = 0; q < nq; q++) { o[q] = p0[q]; o[sx + q] = p1[q]; o[2 * sx + q] = p2[q]; }
  }
}

/* P[j, x] = W[:, x nr : (x + 1) nr] R[:, j] (j = 0..2, x < nx): W contracted over the time
   inputs (the last nr of A's no = nx nr columns) at the stage times 1..3 (R: nr x 3), read-only,
   a block of rows at a time across the columns so that the accumulators stay in registers. */
static void precontract(heli_work *w, int n) {
  const double *W = w->wp[n], *R = w->R[n];
  double *P = w->P[n];
  const int nx = g_nx[n], nr = g_nr[n], st = g_st[n], sx = nx * st / HELI_VL;  /* P's stride over j, in vectors */
  int n0;
  for (n0 = 0; n0 < st; n0 += 16) {
    const double *Wb = W + (size_t)n0 * g_no[n];  /* block n0 / 16 */
    if (st - n0 >= 16) precontract_block(HELI_NV, Wb, R, P, n0, nx, nr, st, sx);
    else precontract_block(HELI_NV / 2, Wb, R, P, n0, nx, nr, st, sx);
  }
}

/* weight_apply on one block (as precontract_block); returns the block's share of the stage-0
   output, lane by lane. */
HELI_BLOCK heli_vd apply_block(const int nq, double *Wb, double *P, const double *B, const double *Bn, int n0,
                               int st, int sx, int nx, int nr, double c0, const double (*restrict ca)[4],
                               const double (*restrict ee)[4]) {
  const int sv = st / HELI_VL;
  const heli_vd *b = (const heli_vd *)(B + n0), *bn = (const heli_vd *)(Bn + n0);
  heli_vd b0[HELI_NV], b1[HELI_NV], b2[HELI_NV], b3[HELI_NV], a0[HELI_NV], rr = {0};
  int x, k, q;
  for (q = 0; q < nq; q++) {
    b0[q] = b[q]; b1[q] = b[sv + q]; b2[q] = b[2 * sv + q]; b3[q] = b[3 * sv + q]; a0[q] = (heli_vd){0};
  }
  for (x = 0; x < nx; x++) {
    heli_vd p1[HELI_NV], p2[HELI_NV], p3[HELI_NV];
    heli_vd *o = (heli_vd *)(P + (size_t)x * st + n0);
    for (q = 0; q < nq; q++) p1[q] = p2[q] = p3[q] = (heli_vd){0};
    for (k = x * nr; k < (x + 1) * nr; k++) {
      heli_vd *w = (heli_vd *)(Wb + (size_t)nq * HELI_VL * k);
      const double k0 = ca[k][0], k1 = ca[k][1], k2 = ca[k][2], k3 = ca[k][3];
      const double e0 = ee[k][0], e1 = ee[k][1], e2 = ee[k][2], e3 = ee[k][3];
      for (q = 0; q < nq; q++) {
        const heli_vd v = c0 * w[q] + k0 * b0[q] + k1 * b1[q] + k2 * b2[q] + k3 * b3[q];
        w[q] = v;
        a0[q] += e0 * v; p1[q] += e1 * v; p2[q] += e2 * v; p3[q] += e3 * v;
      }
    }
    for (q = 0; q < nq; q++) { o[q] = p1[q]; o[sx + q] = p2[q]; o[2 * sx + q] = p3[q]; }
  }
  for (q = 0; q < nq; q++) rr += bn[q] * a0[q];
  return rr;
}

/* Accept: W <- W_new = c0 W + sum_k c_{1+k} B[:,k] A[:,k]^T in place, and from W_new in the
   same pass the next step's contractions: its stage-0 output W_new^T (An (x) Bn) (returned)
   and P (as precontract, at its stage times 1..3: w->R[n], set by the caller). A block of rows
   at a time across all columns: the rows' B values (4 x 16) and the accumulators (4 x 16) stay
   in registers, each weight is loaded and stored once (docs/integration.md).
   *wmax is advanced to a bound on max |W_new|: |c0| wmax + sum_k |c_{1+k}| (Gaussians <= 1). */
static double weight_apply(heli_work *w, int n, const heli_wstep *s, const double *An, const double *Bn,
                           double *wmax) {
  double *W = w->wp[n], *P = w->P[n];
  const double *c = s->c, *A = s->A, *R = w->R[n];
  const int no = s->no, st = s->st, nx = g_nx[n], nr = g_nr[n], sx = nx * (st / HELI_VL);
  const double c0 = c[0];
  /* per column: the update's and the contractions' factors (restrict: the passes' stores into W
     and P never touch them) */
  double (*restrict ca)[4] = w->ca, (*restrict ee)[4] = w->ee;
  double out = 0.0;
  heli_vd rr = {0};
  int n0, r, k, q;
  *wmax = fabs(c0) * *wmax + fabs(c[1]) + fabs(c[2]) + fabs(c[3]) + fabs(c[4]);
  for (k = 0; k < no; k++) {
    r = k % nr;
    ca[k][0] = c[1] * A[k]; ca[k][1] = c[2] * A[k + no];
    ca[k][2] = c[3] * A[k + 2 * no]; ca[k][3] = c[4] * A[k + 3 * no];
    ee[k][0] = An[k]; ee[k][1] = R[r]; ee[k][2] = R[r + nr]; ee[k][3] = R[r + 2 * nr];
  }
  for (n0 = 0; n0 < st; n0 += 16) {
    double *Wb = W + (size_t)n0 * no;  /* block n0 / 16 */
    if (st - n0 >= 16) rr += apply_block(HELI_NV, Wb, P, s->B, Bn, n0, st, sx, nx, nr, c0, (const double (*)[4])ca, (const double (*)[4])ee);
    else rr += apply_block(HELI_NV / 2, Wb, P, s->B, Bn, n0, st, sx, nx, nr, c0, (const double (*)[4])ca,
                              (const double (*)[4])ee);
  }
  for (q = 0; q < HELI_VL; q++) out += rr[q];
  return out;
}

/* The reference values and the networks' time factors at the stage times 1..3 of a step of
   size h from t (into w->rs, w->R). */
static int stage_refs(heli_work *w, const heli_params *p, double t, double h) {
  w->arg[0] = &t; w->arg[1] = &h; w->arg[2] = p->pc; w->arg[3] = p->lat1; w->arg[4] = p->lat2;
  w->res[0] = w->rs; w->res[1] = w->R[0]; w->res[2] = w->R[1];
  return heli_stagefac(w->arg, w->res, w->iw, w->w, 0);
}

/* Make w->rs, w->R and the contractions P those of a step of size h from t (unless they are:
   the accepted step before formed them for its successor in the update's pass). */
static int prepare(heli_work *w, const heli_params *p, double t, double h) {
  if (w->pre_ok && w->pre_t == t && w->pre_h == h) return 0;
  if (stage_refs(w, p, t, h)) return -1;
  w->count_pre++;
  precontract(w, 0);
  precontract(w, 1);
  w->pre_ok = 1; w->pre_t = t; w->pre_h = h;
  return 0;
}

/* The reference values at t into w->r0 (stage 0's: the step and the factors take them). */
static int set_r0(heli_work *w, const heli_params *p, double t) {
  w->count_ref++;
  w->arg[0] = &t; w->arg[1] = p->pc; w->res[0] = w->r0;
  return heli_ref(w->arg, w->res, w->iw, w->w, 0);
}

/* The Kronecker factors A, B of network n from its Gaussians phi, by the generated kernel. */
static int call_factors(heli_work *w, int n, const double *phi, double *A, double *B) {
  w->arg[0] = phi; w->res[0] = A; w->res[1] = B;
  return n == 0 ? HELI_FACTORS1(w->arg, w->res, w->iw, w->w, 0) : HELI_FACTORS2(w->arg, w->res, w->iw, w->w, 0);
}

/* Network n's stage-0 values at (w->r0, xp) (network 2's input needs y1 and network 1's
   switching value): its Gaussians and switching value into w->phi0, w->sw0 (the step takes
   them), and from the Gaussians the Kronecker factors A, B of its regressor. */
static int call_fac(heli_work *w, const heli_params *p, int n, const double *xp, double y1, double *A, double *B) {
  double *phi = w->phi0 + (n == 0 ? 0 : HELI_NPHI1);
  int rc;
  if (n == 0) {
    w->arg[0] = w->r0; w->arg[1] = xp; w->arg[2] = p->pc; w->arg[3] = p->lat1;
    w->res[0] = phi; w->res[1] = &w->sw0[0];
    rc = heli_fac1(w->arg, w->res, w->iw, w->w, 0);
  } else {
    w->arg[0] = w->r0; w->arg[1] = xp; w->arg[2] = &y1; w->arg[3] = &w->sw0[0]; w->arg[4] = p->pc;
    w->arg[5] = p->lat1; w->arg[6] = p->lat2; w->arg[7] = p->pm;
    w->res[0] = phi; w->res[1] = &w->sw0[1];
    rc = heli_fac2(w->arg, w->res, w->iw, w->w, 0);
  }
  if (rc) return rc;
  return call_factors(w, n, phi, A, B);
}

static double call_contract(heli_work *w, int n, const double *W, const double *A, const double *B) {
  double r = 0.0;
  w->arg[0] = W; w->arg[1] = A; w->arg[2] = B; w->res[0] = &r;
  if (n == 0) HELI_CONTRACT1(w->arg, w->res, w->iw, w->w, 0);
  else HELI_CONTRACT2(w->arg, w->res, w->iw, w->w, 0);
  return r;
}

/* W^T (A (x) B) for network n (0, 1) by the generated kernel (for tests; W in node order as in
   x, copied into the layout first). */
double heli_contract_net(heli_work *w, int n, const double *W, const double *A, const double *B) {
  weights_copy(w, n, w->wp[n], (double *)W, 1);
  w->pre_ok = 0;
  return call_contract(w, n, w->wp[n], A, B);
}

/* The Gaussians of each input of network n (0, 1) at z, by the generated kernel (for tests):
   lat column-major (inputs x 3: first centre, spacing, width), phi (HELI_NPHI<n>). */
int heli_gauss_net(heli_work *w, int n, const double *z, const double *lat, double *phi) {
  w->arg[0] = z; w->arg[1] = lat; w->res[0] = phi;
  return n == 0 ? HELI_GAUSS1(w->arg, w->res, w->iw, w->w, 0) : HELI_GAUSS2(w->arg, w->res, w->iw, w->w, 0);
}

/* The Kronecker factors A, B of S = A (x) B of network n (0, 1) from its Gaussians phi, by the
   generated kernel (for tests). */
int heli_factors_net(heli_work *w, int n, const double *phi, double *A, double *B) {
  return call_factors(w, n, phi, A, B);
}

/* The switching value v of network n (0, 1) at z, by the generated kernel (for tests): lat
   column-major (inputs x 3), rr = (r1, r2). */
double heli_switch_net(heli_work *w, int n, const double *z, const double *lat, const double *rr) {
  double v = NAN;
  w->arg[0] = z; w->arg[1] = lat; w->arg[2] = rr; w->res[0] = &v;
  if (n == 0) HELI_SWITCH1(w->arg, w->res, w->iw, w->w, 0);
  else HELI_SWITCH2(w->arg, w->res, w->iw, w->w, 0);
  return v;
}

/* The reference values at the stage times 1..3 of a step of size h from t as the step takes
   them (heli_stagefac: the lane kernel), rs HELI_N_REF x 3 column-major (for tests). */
int heli_stage_refs_net(heli_work *w, const heli_params *p, double t, double h, double *rs) {
  const int rc = stage_refs(w, p, t, h);
  w->pre_ok = 0;  /* w->rs, w->R no longer belong to the contractions P */
  memcpy(rs, w->rs, 3 * HELI_N_REF * sizeof(double));
  return rc;
}

/* Stage-0 network outputs y = W^T S at (t, xp) with the padded weights (S2 needs y1 first),
   and the stage-0 factors into column 0 of the step's sets. */
static void first_stage(heli_work *w, const heli_params *p, double t, const double *xp, double *ws) {
  set_r0(w, p, t);
  call_fac(w, p, 0, xp, 0.0, w->w1.A, w->w1.B);
  ws[0] = call_contract(w, 0, w->wp[0], w->w1.A, w->w1.B);
  call_fac(w, p, 1, xp, ws[0], w->w2.A, w->w2.B);
  ws[1] = call_contract(w, 1, w->wp[1], w->w2.A, w->w2.B);
}

/* The Kronecker factors of the stages 1..3 of network n's step into columns 1..3 of its set,
   from their Gaussians (w->phi[n]): written in place, where the step would copy them out. */
static void stage_factors(heli_work *w, int n, heli_wstep *s) {
  int k;
  for (k = 1; k < 4; k++) call_factors(w, n, w->phi[n] + (k - 1) * g_nphi[n], s->A + k * s->no, s->B + k * s->st);
}

/* One step attempt: the generated ROS34PW2 step (plant, stages, coefficients) and the weights'
   error; xp and the padded weights are not changed. ws: stage-0 network outputs at (t, x);
   wmax: bounds on max |W|. */
static int attempt(heli_work *w, const heli_params *p, double t, double h, const double *xp, const double *ws,
                   const double *atol, const double *atmin, const double *wmax, double rtol, double *xp_new,
                   double *err) {
  int rc = prepare(w, p, t, h);
  if (rc) return rc;
  w->arg[0] = &t; w->arg[1] = &h; w->arg[2] = xp; w->arg[3] = w->P[0]; w->arg[4] = w->P[1]; w->arg[5] = ws;
  w->arg[6] = w->phi0; w->arg[7] = w->sw0; w->arg[8] = w->rs; w->arg[9] = w->r0; w->arg[10] = p->pp;
  w->arg[11] = p->pc; w->arg[12] = p->lat1; w->arg[13] = p->lat2; w->arg[14] = p->pm; w->arg[15] = atol;
  w->arg[16] = &rtol;
  w->res[0] = xp_new; w->res[1] = err; w->res[2] = w->w1.c; w->res[3] = w->phi[0]; w->res[4] = w->w2.c;
  w->res[5] = w->phi[1];
  rc = heli_step(w->arg, w->res, w->iw, w->w, 0);
  if (rc) return rc;
  stage_factors(w, 0, &w->w1);
  stage_factors(w, 1, &w->w2);
  {
    const double *const p1[4] = {w->phi0, w->phi[0], w->phi[0] + HELI_NPHI1, w->phi[0] + 2 * HELI_NPHI1};
    const double *const p2[4] = {w->phi0 + HELI_NPHI1, w->phi[1], w->phi[1] + HELI_NPHI2, w->phi[1] + 2 * HELI_NPHI2};
    gram_from_phi(0, p1, w->w1.g);
    gram_from_phi(1, p2, w->w2.g);
  }
  *err = weight_error(w, &w->w1, w->wp[0], atmin[0], wmax[0], *err);
  *err = weight_error(w, &w->w2, w->wp[1], atmin[1], wmax[1], *err);
  return 0;
}

/* The other factor set of network n's step (its column 0: the next step's stage 0). */
static void other_set(heli_work *w, int n, const heli_wstep *s, double **A, double **B) {
  const int k = s->A == w->fa[n][0] ? 1 : 0;
  *A = w->fa[n][k]; *B = w->fb[n][k];
}

/* Move xp and the weights to the new state in place after the step of size h from t, and
   compute for the next step, of size h_next, its stage-0 outputs ws at (t_new, x), its
   stage-0 factors (into the other sets, which the steps use from then on) and its
   contractions P (prepare). The reference at t_new is the accepted step's last stage's
   (alpha_4 = 1), unless the step landed on a breakpoint (t_new is then not t + h bitwise). */
static void accept(heli_work *w, const heli_params *p, double t, double h, double t_new, double h_next, double *xp,
                   const double *xp_new, double *ws, double *wmax) {
  double *A1, *B1, *A2, *B2;
  int ok;
  if (w->pre_ok && w->pre_t == t && w->pre_h == h && t + h == t_new)
    memcpy(w->r0, w->rs + 2 * HELI_N_REF, HELI_N_REF * sizeof(double));
  else
    set_r0(w, p, t_new);
  ok = stage_refs(w, p, t_new, h_next) == 0;
  memcpy(xp, xp_new, HELI_N_XP * sizeof(double));
  other_set(w, 0, &w->w1, &A1, &B1);
  other_set(w, 1, &w->w2, &A2, &B2);
  call_fac(w, p, 0, xp, 0.0, A1, B1);
  ws[0] = weight_apply(w, 0, &w->w1, A1, B1, &wmax[0]);
  call_fac(w, p, 1, xp, ws[0], A2, B2);
  ws[1] = weight_apply(w, 1, &w->w2, A2, B2, &wmax[1]);
  w->w1.A = A1; w->w1.B = B1; w->w2.A = A2; w->w2.B = B2;
  w->pre_ok = ok; w->pre_t = t_new; w->pre_h = h_next;
}

/* min of a (the weights' atol: validated positive and finite, so no NaN to carry) */
static double min_of(const double *a, int n) {
  double m = HUGE_VAL;
  int i;
#pragma omp simd reduction(min : m)
  for (i = 0; i < n; i++) m = a[i] < m ? a[i] : m;
  return m;
}

/* Per-call setup: factor buffers, the weights' smallest atol and max |W|, and the weights of x
   copied into the padded buffers. */
static int setup(heli_work *w, const double *x, const double *atol, double *atmin, double *wmax) {
  if (!w) return -1;
  w->w1.A = w->fa[0][0]; w->w1.B = w->fb[0][0]; w->w2.A = w->fa[1][0]; w->w2.B = w->fb[1][0];
  atmin[0] = min_of(atol + HELI_N_XP, HELI_N1);
  atmin[1] = min_of(atol + HELI_N_XP + HELI_N1, HELI_N2);
  wmax[0] = absmax(x + HELI_N_XP, HELI_N1);
  wmax[1] = absmax(x + HELI_N_XP + HELI_N1, HELI_N2);
  weights_in(w, x);
  return 0;
}

/* One step (for tests): x_new, the scaled error and the network outputs y at (t, x); the new
   state is formed whatever the error. */
int heli_step_full(heli_work *w, const heli_params *p, double t, double h, const double *x, const double *atol,
                   double rtol, double *x_new, double *err, double *y) {
  double atmin[2], wmax[2], xp_new[HELI_N_XP], ws[2];
  int rc;
  unsigned int fpmode;
  if (setup(w, x, atol, atmin, wmax)) return -1;
  HELI_FTZ_ON(fpmode);
  first_stage(w, p, t, x, y);
  rc = attempt(w, p, t, h, x, y, atol, atmin, wmax, rtol, xp_new, err);
  if (!rc) {
    memcpy(x_new, x, HELI_N_STATE * sizeof(double));
    accept(w, p, t, h, t + h, h, x_new, xp_new, ws, wmax);
    weights_out(w, x_new);
  }
  HELI_FTZ_OFF(fpmode);
  return rc;
}

/* One attempt from (t, x) as heli_step_full (for tests), then the largest difference, relative to
   the largest entry, between the weights' error Gram the attempt used (gram_from_phi, from the
   stages' Gaussians) and the Gram of the factors it formed (gram_of_columns), over both
   networks; -1 on failure. */
double heli_attempt_gram_check(heli_work *w, const heli_params *p, double t, double h, const double *x,
                               const double *atol, double rtol) {
  double atmin[2], wmax[2], xp_new[HELI_N_XP], ws[2], err, G[10], d = 0.0;
  unsigned int fpmode;
  int rc, n, k;
  if (setup(w, x, atol, atmin, wmax)) return -1.0;
  HELI_FTZ_ON(fpmode);
  first_stage(w, p, t, x, ws);
  rc = attempt(w, p, t, h, x, ws, atol, atmin, wmax, rtol, xp_new, &err);
  HELI_FTZ_OFF(fpmode);
  if (rc) return -1.0;
  for (n = 0; n < 2; n++) {
    const heli_wstep *s = n == 0 ? &w->w1 : &w->w2;
    double gmax = 0.0;
    gram_of_columns(s->B, s->ni, s->st, G);
    for (k = 0; k < 10; k++) gmax = fabs(G[k]) > gmax ? fabs(G[k]) : gmax;
    for (k = 0; k < 10; k++) d = fabs(G[k] - s->g[k]) > d * gmax ? fabs(G[k] - s->g[k]) / gmax : d;
  }
  return d;
}

int heli_rhs_eval(heli_work *w, const heli_params *p, double t, const double *x, double *xdot, double *y) {
  if (!w) return -1;
  w->arg[0] = &t; w->arg[1] = x; w->arg[2] = p->pp; w->arg[3] = p->pc; w->arg[4] = p->lat1; w->arg[5] = p->lat2;
  w->arg[6] = p->pm;
  w->res[0] = xdot; w->res[1] = y;
  return heli_rhs(w->arg, w->res, w->iw, w->w, 0);
}

/* The logged signals (controller.AUX, HELI_N_AUX each) of n logged samples: t[n], xp[n][7], y[n][2]. */
int heli_aux_series(heli_work *w, const heli_params *p, int n, const double *t, const double *xp, const double *y,
                    double *aux) {
  int k, rc = 0;
  unsigned int fpmode;
  if (!w) return -1;
  HELI_FTZ_ON(fpmode);
  for (k = 0; k < n && !rc; k++) {
    w->arg[0] = t + k; w->arg[1] = xp + (size_t)k * HELI_N_XP; w->arg[2] = y + 2 * (size_t)k; w->arg[3] = p->pp;
    w->arg[4] = p->pc; w->arg[5] = p->lat1; w->arg[6] = p->lat2; w->arg[7] = p->pm;
    w->res[0] = aux + (size_t)k * HELI_N_AUX;
    rc = heli_aux(w->arg, w->res, w->iw, w->w, 0);
  }
  HELI_FTZ_OFF(fpmode);
  return rc;
}

static int out_of_bounds(const double *x, const double *bounds) {
  int i;
  for (i = 0; i < HELI_N_XP; i++) if (!isfinite(x[i])) return 1;
  if (fabs(x[0]) > bounds[0] || fabs(x[1]) > bounds[1] || fabs(x[5]) > bounds[2]) return 1;
  return 0;
}

/* The size of the attempt from t for the controller's step size h: at most h_max, landing
   exactly on the next breakpoint (or t_end), and halving the rest where a full step would
   leave a sliver before it. A retry stays shorter than h_cap, the attempt it replaces: the
   landing snaps within 1e-13 |target|, which could lengthen a retry back to the rejected
   landing, an endless loop where the landing's error falls too slowly (the reference jumps
   at the breakpoint; seen at tolerances 1000x tighter than the defaults). Sets the target,
   whether the attempt hits it, and h_keep (the size before landing: the controller's basis
   after a landing step). */
static double plan(double t, double h, double h_cap, double t_end, double h_max, const double *breaks,
                   int n_breaks, double *target, int *hit_break, double *h_keep) {
  double tg = t_end;
  int k;
  for (k = 0; k < n_breaks; k++)
    if (breaks[k] > t * (1 + 1e-15) + 1e-15 && breaks[k] < tg) tg = breaks[k];
  if (h > h_max) h = h_max;
  *h_keep = h;
  *hit_break = 0;
  if (t + h >= tg - 1e-13 * fabs(tg) && tg - t < h_cap) { h = tg - t; *hit_break = 1; }
  else if (t + 2 * h > tg) h = 0.5 * (tg - t);
  *target = tg;
  return h;
}

int heli_advance(heli_work *w, const heli_params *p, const heli_control *c, double t0, double t_end, double *x,
                 double *h_io, heli_log *log, heli_stats *stats) {
  double t = t0, h = *h_io, err, h_keep, atmin[2], wmax[2], ws[2], xp_new[HELI_N_XP], h_ceil = HUGE_VAL;
  double h_cap = HUGE_VAL;  /* a retry's bound: the rejected attempt's size (plan) */
  const double h_max = c->h_max, h_restart = c->h_restart;
  const double *breaks = c->breaks;
  const int n_breaks = c->n_breaks;
  int status = HELI_OK, rejected_last = 0, since_rej = 0, k, hit_break;
  unsigned int fpmode;
  if (setup(w, x, c->atol, atmin, wmax)) return -1;
  HELI_FTZ_ON(fpmode);
  /* stage 0 is at (t, x) whatever h: computed once, reused by a retry, and for the next
     step fused into the weight update (accept) */
  first_stage(w, p, t, x, ws);
  for (k = 0; k < n_breaks; k++)
    if (fabs(t0 - breaks[k]) <= 1e-12 * (1 + fabs(t0)) && h > h_restart) h = h_restart;
  while (t < t_end) {
    double target, t_new, h_step;
    if ((long long)stats->accepted >= c->max_steps) { status = HELI_STEP_FAIL; stats->detail = 2; break; }
    h = plan(t, h, h_cap, t_end, h_max, breaks, n_breaks, &target, &hit_break, &h_keep);
    if (attempt(w, p, t, h, x, ws, c->atol, atmin, wmax, c->rtol, xp_new, &err)) err = 1e10;
    if (!isfinite(err)) err = 1e10;
    if (err <= 1.0) {
      /* log the state at the start of the accepted step (ws are its network outputs) */
      if (log->n < log->cap && (t >= log->last + log->dt * (1 - 1e-9) || log->n == 0)) {
        log->t[log->n] = t;
        memcpy(log->xp + (size_t)log->n * HELI_N_XP, x, HELI_N_XP * sizeof(double));
        log->y[2 * (size_t)log->n] = ws[0]; log->y[2 * (size_t)log->n + 1] = ws[1];
        log->n++;
        log->last = t;
      }
      t_new = hit_break ? target : t + h;
      h_step = h;  /* the controller below overwrites h with the next step's size */
      stats->accepted += 1;
      if (stats->h_min == 0 || h < stats->h_min) stats->h_min = h;
      if (h > stats->h_max) stats->h_max = h;
      {
        /* elementary controller, exponent 1/(embedded order + 1); a predictive (Gustafsson)
           controller and smaller safety factors were measured: more work here, because the
           error estimate is noisy along the 1030 rad/s azimuth ripple. Hence also a ceiling
           learnt from rejections: 0.85 x the last rejected step, relaxed by 1 % per accepted
           step and dropped after 50, so the controller does not probe again and again a size
           that just failed (docs/integration.md: 79.8k -> 67.3k attempts on the 78 s run). */
        double e = err > 1e-10 ? err : 1e-10;
        double quot = pow(e, 1.0 / 3.0) / 0.9, hn = hit_break ? (h_keep > h ? h_keep : h) : h;
        if (quot < 0.2) quot = 0.2;       /* grow at most 5x */
        if (quot > 10.0) quot = 10.0;
        if (rejected_last && quot < 1.0) quot = 1.0;
        h = hn / quot;
        if (!rejected_last) h_ceil = ++since_rej > 50 ? HUGE_VAL : 1.01 * h_ceil;
        if (h > h_ceil) h = h_ceil;
      }
      rejected_last = 0;
      h_cap = HUGE_VAL;
      /* the reference is not smooth at a breakpoint: restart with a small step */
      if (hit_break && target < t_end && h > h_restart) { h = h_restart; h_ceil = HUGE_VAL; }
      {
        /* the next attempt's size is known now: its contractions are formed in the update's pass */
        double tg_next, hk_next;
        int hb_next;
        const double h_next = plan(t_new, h, HUGE_VAL, t_end, h_max, breaks, n_breaks, &tg_next, &hb_next, &hk_next);
        accept(w, p, t, h_step, t_new, h_next, x, xp_new, ws, wmax);
      }
      t = t_new;
      /* diverged: *h_io is the last step's size, as before the controller ran (NumPy backend) */
      if (out_of_bounds(x, c->bounds)) { h = h_step; status = HELI_DIVERGED; break; }
    } else {
      double fac = 0.9 * pow(err, -1.0 / 3.0);
      if (fac < 0.1) fac = 0.1;
      h_ceil = 0.85 * h;
      h_cap = h;
      since_rej = 0;
      h = h * fac;
      stats->rejected += 1;
      rejected_last = 1;
      if (h < 1e-14 * (1 + fabs(t))) {
        status = (err >= 1e10) ? HELI_DIVERGED : HELI_STEP_FAIL;
        stats->detail = 1;
        break;
      }
    }
  }
  stats->t = t;
  *h_io = h;
  weights_out(w, x);
  HELI_FTZ_OFF(fpmode);
  return status;
}
