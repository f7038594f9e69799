/* The track window's predictive macro step, compiled: models/track_dynamics.py TrackWindow.step_predictive
 * on its common path (local influence columns, no static first step) with what TrackSubsystem.do_step does
 * around it (axle positions, window placement and shift, Hermite points, rail-head values, irregularities,
 * the published rail model), in the same order as the numpy reference, on the reference's own arrays; within
 * the HHT step's product and banded solve the sums are taken in another order (for speed: independent sums,
 * the farther terms of a substitution first), on operands models/kernels.py TrackKernel derives once from the
 * window's (the operator's three blocks on one pattern, its equal rows as stencils; each plane's band).
 *
 * railcosim_track_step returns 0 when it did the step, 1 when the step needs the reference (the first step
 * after the static initialisation, a correction near a window end, an axle off the track or off the
 * irregularity profile, a wheel that moved more than MAX_OFFSET bays): nothing has changed then, and the
 * caller runs the numpy step, which also raises the errors. */
#include <math.h>
#include <stddef.h>
#include <string.h>

typedef ptrdiff_t idx_t;

#define KMAX 64  /* axles */

/* GCC's function multiversioning (an ifunc picks the clone at load time): for the vectorised loops only, and
 * never FMA (a fused multiply-add would round otherwise than the plain build) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && !defined(RAILCOSIM_NO_CLONES)
#define CLONES __attribute__((target_clones("avx2", "default")))
#else
#define CLONES
#endif

typedef struct {
    int k;                 /* axles */
    int n;                 /* window DOF, both planes */
    int nv;                /* of which vertical (the first) */
    int n_st, n_win, n_total, m, max_offset, u_band;
    int np_[2], off[2], cnt[2];
    int has_irr, n_int;
    double h, spacing, lead, length_m, alpha, c0, c1;
    double irr_x0, irr_x_end, irr_dx;
    const double* u;
    const idx_t* i_x;      /* [k] */
    const idx_t* i_vx;     /* [k] */
    const idx_t* i_F;      /* [2 (plane)][k][2 (side)] */
    double* y;
    const idx_t* o_motion; /* [2 (X, V)][2 (plane)][k][2 (side)] */
    const idx_t* o_model;  /* [6 (term)][2][k][2] */
    double* S;             /* [2][4n] */
    double* F;             /* [2][n] */
    double* f_held;        /* [2][k][2] */
    double* ctl;           /* [0] origin, [1] first (1.0 / 0.0) */
    const idx_t* pt_base;  /* [2 (plane)][2 (side)][4] */
    const double* corr_ops[2];  /* [16][2 cnt] */
    const double* corr_z[2];    /* [8][cnt] */
    const double* corr;    /* [3][2] */
    const double* update;  /* [3][4] */
    const double* herm;    /* [4][4] */
    /* [A_v A_a -K] by rows, the three blocks on one pattern (the union of theirs), as stencils: the rows with the
     * same entries at the same column offsets (the track is uniform: a DOF's rows at all inner stations) share
     * one. Stencil t has the offsets a_offs[a_tptr[t] .. a_tptr[t + 1]) (column - row), each with its three
     * entries a_vals [.][3] (A_v, A_a, -K; 0 where a block has none), and is the rows a_rows[a_rptr[t] ..
     * a_rptr[t + 1]) */
    const int* a_tptr;
    const int* a_offs;
    const double* a_vals;
    const int* a_rptr;
    const int* a_rows;
    const double* fac;     /* K_hat = U^T U, banded Cholesky factor, LAPACK upper storage by columns [n][u + 1] */
    const double* inv_diag; /* [n] its diagonal's reciprocals */
    int band[2];           /* U's half-bandwidth in each plane (<= u_band: the lateral block's is less) */
    int a_nt;              /* stencils of the rhs operator */
    const double* tab;     /* [2D + 1][24][32] */
    const double* irr;     /* [n_int][8][4] */
    double* work;          /* [2n] */
} TrkStep;

static void points(const TrkStep* s, const double* x, int inside, idx_t* e, double* w) {
    for (int j = 0; j < s->k; j++) {
        const double q = x[j] / s->spacing;
        double xi;
        idx_t ej;
        if (inside) {
            ej = (idx_t)q;
            xi = q - (double)ej;
        } else {
            ej = (idx_t)floor(q);
            if (ej > s->n_st - 2) ej = s->n_st - 2;
            if (ej < 0) ej = 0;
            xi = q - (double)ej;
            if (xi > 1.0) xi = 1.0;
            if (xi < 0.0) xi = 0.0;
        }
        e[j] = ej;
        const double p[4] = {1.0, xi, xi * xi, pow(xi, 3.0)};
        for (int c = 0; c < 4; c++)
            w[j * 4 + c] = p[0] * s->herm[c] + p[1] * s->herm[4 + c] + p[2] * s->herm[8 + c] + p[3] * s->herm[12 + c];
    }
}

static void shift(const TrkStep* s, int stations) {
    for (int p = 0; p < 2; p++) {
        const int lo = s->off[p], len = s->np_[p] * s->n_st, kk = stations * s->np_[p];
        for (int r = 0; r < 8 + 2; r++) {
            double* a = r < 8 ? s->S + (size_t)(r / 4) * 4 * s->n + (size_t)(r % 4) * s->n + lo
                              : s->F + (size_t)(r - 8) * s->n + lo;
            if (kk < len) {
                memmove(a, a + kk, sizeof(double) * (len - kk));
                memset(a + len - kk, 0, sizeof(double) * kk);
            } else {
                memset(a, 0, sizeof(double) * len);
            }
        }
    }
}

/* sum of a[t] * x[t], t = 0..cnt-1, in two independent sums (even and odd t) */
static inline double dot2(const double* restrict a, const double* restrict x, int cnt) {
    double s0 = 0.0, s1 = 0.0;
    int t = 0;
    for (; t + 1 < cnt; t += 2) {
        s0 += a[t] * x[t];
        s1 += a[t + 1] * x[t + 1];
    }
    if (t < cnt) s0 += a[t] * x[t];
    return s0 + s1;
}

/* row j of U^T y = b (jj in its plane, band B), prev = y[j - 1] (kept in a register by the caller) */
static inline double fwd_row(const double* restrict ab, const double* restrict rd, const double* restrict b, int u,
                             int j, int jj, int B, double prev) {
    const double* restrict col = ab + (size_t)j * (u + 1) + u;  /* col[-d] = U[j - d][j] */
    if (jj >= B && B > 0)  /* the full band (B a constant where the caller knows it) */
        return ((b[j] - dot2(col - B, b + j - B, B - 1)) - col[-1] * prev) * rd[j];
    const int m = jj < B ? jj : B;  /* rows j - m .. j - 1 */
    if (m == 0) return b[j] * rd[j];
    return ((b[j] - dot2(col - m, b + j - m, m - 1)) - col[-1] * prev) * rd[j];
}

/* sum of a[t * st] * x[t], t = 0..cnt-1, in two independent sums (even and odd t) */
static inline double dot2s(const double* restrict a, int st, const double* restrict x, int cnt) {
    double s0 = 0.0, s1 = 0.0;
    int t = 0;
    for (; t + 1 < cnt; t += 2) {
        s0 += a[t * st] * x[t];
        s1 += a[(t + 1) * st] * x[t + 1];
    }
    if (t < cnt) s0 += a[t * st] * x[t];
    return s0 + s1;
}

/* row j of U x = y: rest rows after it in its plane (band B), prev = x[j + 1]; U's row j from the storage by
 * columns, U[j][j + d] = fac[j + d][u - d] = (fac[j] + u)[d u] (stride u) */
static inline double bwd_row(const double* restrict ab, const double* restrict rd, const double* restrict b, int u,
                             int j, int rest, int B, double prev) {
    const double* restrict row = ab + (size_t)j * (u + 1) + u;  /* row[d u] = U[j][j + d] */
    if (rest >= B && B > 0)  /* the full band */
        return ((b[j] - dot2s(row + 2 * u, u, b + j + 2, B - 1)) - row[u] * prev) * rd[j];
    const int m = rest < B ? rest : B;  /* rows j + 1 .. j + m */
    if (m == 0) return b[j] * rd[j];
    return ((b[j] - dot2s(row + 2 * u, u, b + j + 2, m - 1)) - row[u] * prev) * rd[j];
}

static inline void pbtrs_bands(const TrkStep* s, double* restrict b, const int u, const int B0, const int B1);

static void pbtrs_upper(const TrkStep* s, double* restrict b) {
    /* the track model's bands (8 vertical and 5 lateral DOF a station: 9 and 6) with the bands known to the
     * compiler (the full band's sums unrolled), any other with them read */
    if (s->u_band == 9 && s->band[0] == 9 && s->band[1] == 6)
        pbtrs_bands(s, b, 9, 9, 6);
    else
        pbtrs_bands(s, b, s->u_band, s->band[0], s->band[1]);
}

static inline void pbtrs_bands(const TrkStep* s, double* restrict b, const int u, const int B0, const int B1) {
    /* b <- K_hat^-1 b, K_hat = U^T U: U^T y = b, then U x = y, U in LAPACK upper band storage by columns
     * (fac[j][u + i - j] = U[i][j], i <= j: the forward substitution's operand contiguous, the backward one's
     * at stride u), with the reciprocals of the diagonal in inv_diag. Each row's value is its right-hand side
     * less the sum of the products with the values solved before it, the farther ones first (two independent
     * sums) and the nearest (the value just solved, carried in a register) last, so that only the last product,
     * difference and scaling wait for the previous row. The two planes are independent blocks of the one band
     * (vertical rows 0..nv-1, lateral nv..n-1), each with its own bandwidth (band; U is zero beyond it, the
     * lateral block's band is padded in the shared storage): their substitutions are interleaved, two
     * independent chains, the longer plane's rest alone. */
    const double* restrict ab = s->fac;
    const double* restrict rd = s->inv_diag;
    const int N0 = s->nv, N1 = s->n - s->nv;
    const int lo1 = N0, nmin = N0 < N1 ? N0 : N1;
    double p0 = 0.0, p1 = 0.0;
    int jj = 0;
    for (; jj < nmin; jj++) { /* U^T y = b */
        const double v0 = fwd_row(ab, rd, b, u, jj, jj, B0, p0);
        const double v1 = fwd_row(ab, rd, b, u, lo1 + jj, jj, B1, p1);
        b[jj] = p0 = v0;
        b[lo1 + jj] = p1 = v1;
    }
    for (; jj < N0; jj++) b[jj] = p0 = fwd_row(ab, rd, b, u, jj, jj, B0, p0);
    for (; jj < N1; jj++) b[lo1 + jj] = p1 = fwd_row(ab, rd, b, u, lo1 + jj, jj, B1, p1);
    for (jj = N0 - 1; jj >= nmin; jj--) b[jj] = p0 = bwd_row(ab, rd, b, u, jj, N0 - 1 - jj, B0, p0); /* U x = y */
    for (jj = N1 - 1; jj >= nmin; jj--) b[lo1 + jj] = p1 = bwd_row(ab, rd, b, u, lo1 + jj, N1 - 1 - jj, B1, p1);
    for (jj = nmin - 1; jj >= 0; jj--) {
        const double v0 = bwd_row(ab, rd, b, u, jj, N0 - 1 - jj, B0, p0);
        const double v1 = bwd_row(ab, rd, b, u, lo1 + jj, N1 - 1 - jj, B1, p1);
        b[jj] = p0 = v0;
        b[lo1 + jj] = p1 = v1;
    }
}

/* S1[r] = U[r][0] V + U[r][1] A + U[r][2] X + U[r][3] dX, r = 0..2 (V, A, X at the step's end), S0 = [V A X dX] */
CLONES static void newmark_update(double* restrict S1, const double* restrict S0, const double* restrict U, int n) {
    const double* restrict V = S0;
    const double* restrict A = S0 + n;
    const double* restrict X = S0 + 2 * (size_t)n;
    const double* restrict dX = S0 + 3 * (size_t)n;
    for (int r = 0; r < 3; r++) {
        const double u0 = U[r * 4], u1 = U[r * 4 + 1], u2 = U[r * 4 + 2], u3 = U[r * 4 + 3];
        double* restrict out = S1 + (size_t)r * n;
        for (int i = 0; i < n; i++) out[i] = u0 * V[i] + u1 * A[i] + u2 * X[i] + u3 * dX[i];
    }
}

/* S0[r] = S1[r] + (C[r][0] d1 + C[r][1] d0), r = 0..2: the corrected S2 becomes the new S1 */
CLONES static void apply_correction(double* restrict S0, const double* restrict S1, const double* restrict d1,
                                    const double* restrict d0, const double* restrict C, int n) {
    for (int r = 0; r < 3; r++) {
        const double c0 = C[r * 2], c1 = C[r * 2 + 1];
        double* restrict out = S0 + (size_t)r * n;
        const double* restrict in = S1 + (size_t)r * n;
        for (int i = 0; i < n; i++) out[i] = in[i] + (c0 * d1[i] + c1 * d0[i]);
    }
}

/* rhs[i] = -a F0[i] + (1 + a) F1[i] + ([A_v A_a -K] [V; A; X])[i] for the cnt rows i = rows[t] of one stencil
 * (len entries: offs, vals): three independent sums */
static inline void rhs_rows(double* restrict rhs, const double* restrict F, const double* restrict S0, double a, int n,
                            const int* restrict rows, int cnt, const int* restrict offs, const double* restrict vals,
                            const int len) {
    for (int t = 0; t < cnt; t++) {
        const int i = rows[t];
        const double* restrict V0 = S0 + i;
        const double* restrict A0 = S0 + n + i;
        const double* restrict X0 = S0 + 2 * (size_t)n + i;
        double av = 0.0, aa = 0.0, ax = 0.0;
        for (int q = 0; q < len; q++) {
            const int c = offs[q];
            av += vals[3 * q] * V0[c];
            aa += vals[3 * q + 1] * A0[c];
            ax += vals[3 * q + 2] * X0[c];
        }
        rhs[i] = (-a * F[i] + (1.0 + a) * F[n + i]) + ((av + aa) + ax);
    }
}

static void hht(const TrkStep* s) {
    const int n = s->n;
    double* S0 = s->S;
    double* S1 = s->S + 4 * (size_t)n;
    double* rhs = S0 + 3 * (size_t)n;
    const double a = s->alpha;
    for (int t = 0; t < s->a_nt; t++) {
        const int len = s->a_tptr[t + 1] - s->a_tptr[t], cnt = s->a_rptr[t + 1] - s->a_rptr[t];
        const int* restrict r = s->a_rows + s->a_rptr[t];
        const int* restrict o = s->a_offs + s->a_tptr[t];
        const double* restrict v = s->a_vals + 3 * (size_t)s->a_tptr[t];
        switch (len) {  /* the common counts with the count known to the compiler (the loop unrolled) */
#define RUN(L) \
    case L: rhs_rows(rhs, s->F, S0, a, n, r, cnt, o, v, L); break;
        RUN(1) RUN(2) RUN(3) RUN(4) RUN(5) RUN(6) RUN(7) RUN(8) RUN(9) RUN(10) RUN(11) RUN(12)
#undef RUN
        default: rhs_rows(rhs, s->F, S0, a, n, r, cnt, o, v, len);
        }
    }
    pbtrs_upper(s, rhs);
    newmark_update(S1, S0, s->update, n);
}

/* [dX1 | dX0] of one axle in one plane: t1 += g^T op[:, :cnt], t0 += g[:8]^T op[:8, cnt:] (the rows of g1 have no
 * dX0 part; with has_g1 0, g1 is zero and its rows are left out), op [16][2 cnt] by rows. Contiguous and
 * vectorised along the stations' DOF, eight rows a pass; GCC compiles an AVX2 clone too, chosen when the
 * machine has it (the same operations, in the same order, on wider vectors: the same results). */
CLONES static void correct_axle(double* restrict t1, double* restrict t0, const double* restrict op,
                                const double* restrict g, int cnt, int has_g1) {
    const size_t w = 2 * (size_t)cnt;
    {
        const double g0 = g[0], g1 = g[1], g2 = g[2], g3 = g[3], g4 = g[4], g5 = g[5], g6 = g[6], g7 = g[7];
        const double* restrict o0 = op;
        const double* restrict o1 = o0 + w;
        const double* restrict o2 = o1 + w;
        const double* restrict o3 = o2 + w;
        const double* restrict o4 = o3 + w;
        const double* restrict o5 = o4 + w;
        const double* restrict o6 = o5 + w;
        const double* restrict o7 = o6 + w;
        for (int c = 0; c < cnt; c++) {
            t1[c] += ((g0 * o0[c] + g1 * o1[c]) + (g2 * o2[c] + g3 * o3[c])) +
                     ((g4 * o4[c] + g5 * o5[c]) + (g6 * o6[c] + g7 * o7[c]));
            t0[c] += ((g0 * o0[cnt + c] + g1 * o1[cnt + c]) + (g2 * o2[cnt + c] + g3 * o3[cnt + c])) +
                     ((g4 * o4[cnt + c] + g5 * o5[cnt + c]) + (g6 * o6[cnt + c] + g7 * o7[cnt + c]));
        }
    }
    if (has_g1) {
        const double g0 = g[8], g1 = g[9], g2 = g[10], g3 = g[11], g4 = g[12], g5 = g[13], g6 = g[14], g7 = g[15];
        const double* restrict o0 = op + 8 * w;
        const double* restrict o1 = o0 + w;
        const double* restrict o2 = o1 + w;
        const double* restrict o3 = o2 + w;
        const double* restrict o4 = o3 + w;
        const double* restrict o5 = o4 + w;
        const double* restrict o6 = o5 + w;
        const double* restrict o7 = o6 + w;
        for (int c = 0; c < cnt; c++)
            t1[c] += ((g0 * o0[c] + g1 * o1[c]) + (g2 * o2[c] + g3 * o3[c])) +
                     ((g4 * o4[c] + g5 * o5[c]) + (g6 * o6[c] + g7 * o7[c]));
    }
}

int railcosim_track_step(const TrkStep* s) {
    const int k = s->k, n = s->n;
    if (k > KMAX) return 1;
    const double h = s->h, sp = s->spacing;
    double xs[3][KMAX], vx[KMAX];
    double lo[3], hi[3];
    for (int j = 0; j < k; j++) {
        vx[j] = s->u[s->i_vx[j]];
        xs[0][j] = s->u[s->i_x[j]];
    }
    for (int t = 1; t < 3; t++)
        for (int j = 0; j < k; j++) xs[t][j] = xs[t - 1][j] + vx[j] * h;
    for (int t = 0; t < 3; t++) {
        lo[t] = hi[t] = xs[t][0];
        for (int j = 1; j < k; j++) {
            lo[t] = xs[t][j] < lo[t] ? xs[t][j] : lo[t];
            hi[t] = xs[t][j] > hi[t] ? xs[t][j] : hi[t];
        }
    }
    if (s->ctl[1] != 0.0) return 1;                             /* the first step: static correction */
    if (lo[1] < 0.0 || hi[1] > s->length_m) return 1;          /* off the track */
    /* the window's place */
    int origin = (int)s->ctl[0], want = origin;
    if (s->n_win < s->n_total) {
        int wnt = (int)ceil((hi[2] + s->lead) / sp) - (s->n_win - 1);
        if (wnt < 0) wnt = 0;
        if (wnt > s->n_total - s->n_win) wnt = s->n_total - s->n_win;
        if (wnt > origin) want = wnt;
    }
    const double x0 = want * sp;
    const double lo_all = fmin(fmin(lo[0], lo[1]), lo[2]), hi_all = fmax(fmax(hi[0], hi[1]), hi[2]);
    const int inside = lo_all >= x0 && hi_all < x0 + sp * (s->n_win - 2);
    idx_t e[3][KMAX];
    double w[3][KMAX * 4], xl[KMAX];
    for (int t = 0; t < 3; t++) {
        for (int j = 0; j < k; j++) xl[j] = xs[t][j] - x0;
        points(s, xl, inside, e[t], w[t]);
    }
    const int local = floor((fmin(lo[0], lo[1]) - x0) / sp) >= s->m &&
                      floor((fmax(hi[0], hi[1]) - x0) / sp) + s->m + 1 <= s->n_st - 1;
    double f[2][KMAX][2], df[2][KMAX][2];
    int any = 0;
    for (int p = 0; p < 2; p++)
        for (int j = 0; j < k; j++)
            for (int sd = 0; sd < 2; sd++) {
                f[p][j][sd] = s->u[s->i_F[(p * k + j) * 2 + sd]];
                df[p][j][sd] = f[p][j][sd] - s->f_held[(p * k + j) * 2 + sd];
                any |= df[p][j][sd] != 0.0;
            }
    if (any && !local) return 1;                               /* exact solves near a window end */
    const int D = s->max_offset;
    for (int j = 0; j < k; j++) {
        const idx_t dd = e[2][j] - e[1][j];
        if (dd < -D || dd > D) return 1;
    }
    const double lo12 = fmin(lo[1], lo[2]), hi12 = fmax(hi[1], hi[2]);
    if (s->has_irr && (lo12 < s->irr_x0 - 1e-9 || hi12 > s->irr_x_end + 1e-9)) return 1;
    /* --- from here on the step is done --- */
    if (want > origin) {
        shift(s, want - origin);
        s->ctl[0] = want;
    }
    double* S0 = s->S;
    double* S1 = s->S + 4 * (size_t)n;
    if (!any) {
        memcpy(S0, S1, sizeof(double) * 4 * (size_t)n);
    } else {
        double* d1 = s->work;      /* dX1 */
        double* d0 = s->work + n;  /* dX0 */
        memset(s->work, 0, sizeof(double) * 2 * (size_t)n);
        for (int p = 0; p < 2; p++) {
            const int cnt = s->cnt[p], npp = s->np_[p], off = s->off[p];
            const double* op = s->corr_ops[p];
            for (int j = 0; j < k; j++) {
                const int same = e[0][j] == e[1][j];
                double g[16];
                for (int gi = 0; gi < 2; gi++)
                    for (int sd = 0; sd < 2; sd++)
                        for (int c = 0; c < 4; c++) g[gi * 8 + sd * 4 + c] = df[p][j][sd] * w[gi][j * 4 + c];
                const idx_t o = off + (e[0][j] - s->m) * npp;
                /* an axle that crosses a sleeper (e1 != e0) has no g1 part here (its rows' products are zeros) */
                correct_axle(d1 + o, d0 + o, op, g, cnt, same);
                if (!same) {
                    const idx_t o1 = off + (e[1][j] - s->m) * npp;
                    double g1[8];
                    for (int sd = 0; sd < 2; sd++)
                        for (int c = 0; c < 4; c++) g1[sd * 4 + c] = df[p][j][sd] * w[1][j * 4 + c];
                    double* restrict t1c = d1 + o1;
                    for (int r = 0; r < 8; r++) {
                        const double* restrict zrow = s->corr_z[p] + (size_t)r * cnt;
                        for (int c = 0; c < cnt; c++) t1c[c] += g1[r] * zrow[c];
                    }
                }
            }
        }
        apply_correction(S0, S1, d1, d0, s->corr, n);
    }
    /* the loads at T + h and T + 2h, and one HHT step S1 -> S2 */
    memset(s->F, 0, sizeof(double) * 2 * (size_t)n);
    for (int t = 0; t < 2; t++)
        for (int j = 0; j < k; j++)
            for (int p = 0; p < 2; p++)
                for (int sd = 0; sd < 2; sd++)
                    for (int c = 0; c < 4; c++) {
                        const idx_t at = s->pt_base[(p * 2 + sd) * 4 + c] + e[t + 1][j] * s->np_[p];
                        s->F[(size_t)t * n + at] += f[p][j][sd] * w[t + 1][j * 4 + c];
                    }
    hht(s);
    for (int p = 0; p < 2; p++)
        for (int j = 0; j < k; j++)
            for (int sd = 0; sd < 2; sd++) s->f_held[(p * k + j) * 2 + sd] = f[p][j][sd];
    /* outputs: rail values of S1 at T + h and S2 at T + 2h, irregularities, the rail model */
    double rail[2][2][2][KMAX][2];  /* [set][X, V][plane][axle][side] */
    for (int t = 0; t < 2; t++)
        for (int q = 0; q < 2; q++)
            for (int p = 0; p < 2; p++)
                for (int j = 0; j < k; j++)
                    for (int sd = 0; sd < 2; sd++) {
                        const double* base = s->S + (size_t)t * 4 * n + (q == 0 ? 2 * (size_t)n : 0);
                        double acc = 0.0;
                        for (int c = 0; c < 4; c++)
                            acc += base[s->pt_base[(p * 2 + sd) * 4 + c] + e[t + 1][j] * s->np_[p]] * w[t + 1][j * 4 + c];
                        rail[t][q][p][j][sd] = acc;
                    }
    if (s->has_irr) {
        for (int t = 0; t < 2; t++)
            for (int j = 0; j < k; j++) {
                const double sx = (xs[t + 1][j] - s->irr_x0) / s->irr_dx;
                idx_t i = (idx_t)sx;
                if (hi12 >= s->irr_x_end - s->irr_dx && i > s->n_int - 1) i = s->n_int - 1;
                const double tt = sx - (double)i;
                const double pw[4] = {1.0, tt, tt * tt, pow(tt, 3.0)};
                const double* cf = s->irr + (size_t)i * 32;
                for (int r = 0; r < 8; r++) {
                    double v = cf[r * 4] * pw[0] + cf[r * 4 + 1] * pw[1] + cf[r * 4 + 2] * pw[2] + cf[r * 4 + 3] * pw[3];
                    const int p = r / 4, sd = (r / 2) % 2, q = r % 2;
                    if (q == 1) v *= vx[j];
                    rail[t][q][p][j][sd] += v;
                }
            }
    }
    for (int q = 0; q < 2; q++)
        for (int p = 0; p < 2; p++)
            for (int j = 0; j < k; j++)
                for (int sd = 0; sd < 2; sd++)
                    s->y[s->o_motion[((q * 2 + p) * k + j) * 2 + sd]] = rail[0][q][p][j][sd];
    for (int j = 0; j < k; j++) {
        const double* T = s->tab + (size_t)(e[2][j] - e[1][j] + D) * 24 * 32;
        double o[32];
        for (int t = 0; t < 2; t++)
            for (int a = 0; a < 4; a++)
                for (int b = 0; b < 4; b++) o[t * 16 + a * 4 + b] = w[2][j * 4 + a] * w[t + 1][j * 4 + b];
        double r24[24];
        for (int r = 0; r < 24; r++) {
            double acc = 0.0;
            for (int c = 0; c < 32; c++) acc += T[r * 32 + c] * o[c];
            r24[r] = acc;
        }
        for (int p = 0; p < 2; p++)
            for (int sd = 0; sd < 2; sd++) {
                for (int term = 0; term < 4; term++)
                    s->y[s->o_model[(((term + 2) * 2 + p) * k + j) * 2 + sd]] = r24[(term * 2 + p) * 2 + sd];
                for (int q = 0; q < 2; q++)
                    s->y[s->o_model[((q * 2 + p) * k + j) * 2 + sd]] =
                        rail[1][q][p][j][sd] - r24[((4 + q) * 2 + p) * 2 + sd] * f[p][j][sd];
            }
    }
    return 0;
}

/* The rigid track's step (models/subsystems.py RigidTrackSubsystem._outputs): the rails are the irregularities,
 * at the axles at the end of the step (``advance`` 1, do_step) or now (0, initialize), and the rail model of the
 * coming step (the irregularity one step further, within the track; zero compliance). Returns 0 done, 1 handed
 * back untouched (an axle off the track or off the irregularity profile: the reference raises). */
typedef struct {
    int k, has_irr, n_int, advance;
    double h, length_m, irr_x0, irr_x_end, irr_dx;
    const double* u;
    const idx_t* i_x;
    const idx_t* i_vx;
    double* y;
    const idx_t* o_motion; /* [2 (X, V)][2 (plane)][k][2 (side)] */
    const idx_t* o_model;  /* [6 (term)][2][k][2] */
    const double* irr;     /* [n_int][8][4] */
} RigStep;

int railcosim_rigid_step(const RigStep* s) {
    const int k = s->k;
    if (k > KMAX) return 1;
    double xs[2][KMAX], vx[KMAX];
    double lo = INFINITY, hi = -INFINITY;
    for (int j = 0; j < k; j++) {
        vx[j] = s->u[s->i_vx[j]];
        const double x = s->advance ? s->u[s->i_x[j]] + vx[j] * s->h : s->u[s->i_x[j]];
        if (x < 0.0 || x > s->length_m) return 1;
        xs[0][j] = x;
        const double x2 = x + vx[j] * s->h;
        xs[1][j] = x2 < s->length_m ? x2 : s->length_m;
    }
    for (int t = 0; t < 2; t++)
        for (int j = 0; j < k; j++) {
            lo = xs[t][j] < lo ? xs[t][j] : lo;
            hi = xs[t][j] > hi ? xs[t][j] : hi;
        }
    if (s->has_irr && (lo < s->irr_x0 - 1e-9 || hi > s->irr_x_end + 1e-9)) return 1;
    for (int t = 0; t < 2; t++)
        for (int j = 0; j < k; j++) {
            double r[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            if (s->has_irr) {
                const double sx = (xs[t][j] - s->irr_x0) / s->irr_dx;
                idx_t i = (idx_t)sx;
                if (hi >= s->irr_x_end - s->irr_dx && i > s->n_int - 1) i = s->n_int - 1;
                const double tt = sx - (double)i;
                const double pw[4] = {1.0, tt, tt * tt, pow(tt, 3.0)};
                const double* cf = s->irr + (size_t)i * 32;
                for (int q = 0; q < 8; q++) {
                    r[q] = cf[q * 4] * pw[0] + cf[q * 4 + 1] * pw[1] + cf[q * 4 + 2] * pw[2] + cf[q * 4 + 3] * pw[3];
                    if (q % 2 == 1) r[q] *= vx[j];
                }
            }
            for (int q = 0; q < 8; q++) {
                const int p = q / 4, sd = (q / 2) % 2, vq = q % 2;
                const idx_t* o = t == 0 ? s->o_motion : s->o_model;  /* the model's terms 0, 1: next, v_next */
                s->y[o[((vq * 2 + p) * k + j) * 2 + sd]] = r[q];
            }
        }
    for (int term = 2; term < 6; term++)
        for (int p = 0; p < 2; p++)
            for (int j = 0; j < k; j++)
                for (int sd = 0; sd < 2; sd++) s->y[s->o_model[((term * 2 + p) * k + j) * 2 + sd]] = 0.0;
    return 0;
}
