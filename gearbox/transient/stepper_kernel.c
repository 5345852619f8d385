/* Sequential part of the stepper method "fast" (gearbox/transient/exponential.py), in C.
 *
 * One call advances the state x = [q; q'] over the sub-steps of one or many communication
 * intervals. Per sub-step it evaluates the mesh functions at the s collocation nodes, forms the
 * low-rank stage system of the exponential collocation and applies the sub-step map (the same
 * equations as SubstepMaps.step of gearbox/transient/integrators.py, written out):
 *
 *   u_j = -D_j z_j + f_j                       node inputs, D_j = dS at node j (2x2 per mesh)
 *   z_0 = Cz x                                 the node-0 deflections are known
 *   (I + [G_ij D_j]) z' = CzE' x + G'_0 u_0 + sum_j>=1 G'_j f_j + G'_t tau     (i, j >= 1)
 *   x_next = E x + sum_j H_j u_j + H_t tau
 *
 * The mesh functions come either from the dense harmonic table (a0, a1, a2, e, a0 e, a1 e
 * per mesh, kind 0) or, kind 1, from the contact length Gamma, the load offset h and the STE e
 * of each mesh, with a0 = K Gamma, a1 = K Gamma h, a2 = K (Gamma h^2 + Gamma^3 / 12) formed at
 * the node (eq. 15): a2 as a series carries thousands of orders where Gamma, h, e carry tens.
 *
 * Built without -ffast-math and with -ffp-contract=off: the results depend on the source and
 * the platform's libm only (the run logs name the kernel; replay uses the same one).
 * No allocation, no global state: everything lives in the caller's buffers.
 */
#define _POSIX_C_SOURCE 200112L   /* clock_gettime */
#include <math.h>
#include <string.h>
#include <time.h>

#define GBX_VERSION 2

typedef struct {
    int n2, r, s, g, n_mesh;     /* state size, 2 n_mesh, nodes, torque inputs, meshes */
    int kind;                    /* 0: table of 6 columns per mesh; 1: Gamma, h, e per mesh */
    int n_ord, n_col;            /* harmonic orders, complex columns of P */
    int direct;                  /* 1: exp(i k phi) by cos/sin of each order; 0: BSGS */
    int L, n_giant;              /* baby-step giant-step: k = L q + r */
    double period, inv_lcm;      /* common period [rad], 1 / lcm(period_revs) */
    const double *E, *H, *Ht, *CzE, *G, *Gt, *Cz;   /* CollocationMatrices, C order */
    const double *nodes;         /* s node fractions of the sub-step */
    const double *means;         /* (n_mesh, 6) mean of each mesh function */
    const double *K;             /* (n_mesh,) stiffness per length [N/m^2] (kind 1) */
    const double *orders;        /* (n_ord,) integer orders, as doubles */
    const int *q_idx, *r_idx;    /* (n_ord,) giant and baby index of each order */
    const double *P;             /* (n_ord, n_col, 2) coefficients (re, im), weights included */
    double *work;                /* scratch, gbx_work_size doubles */
    const double *W;             /* (r, n2 / 2) mesh rows w0, w1 of each mesh (the outputs) */
} gbx_model;

int gbx_version(void) { return GBX_VERSION; }

/* Scratch layout: table (exponentials, columns) | node values | stage system | two states. */
static long off_vals(const gbx_model *m)
{
    return 2L * (m->n_ord + m->L + m->n_giant + 2) + 2L * m->n_col;
}

static long off_stage(const gbx_model *m) { return off_vals(m) + 6L * m->s * m->n_mesh; }

static long off_states(const gbx_model *m)
{
    long q = (long)(m->s - 1) * m->r;
    /* D (s r 2) | f (s r) | A (q q) | z (q) | u (s r) | z_0 (r) */
    return off_stage(m) + 4L * m->s * m->r + q * q + q + m->r;
}

/* past the states: the node factors exp(i k a hn c_i) of the nodes i >= 1 at a constant speed,
 * behind a header (valid, a, hn), and the exponentials of one node */
static long off_factors(const gbx_model *m) { return off_states(m) + 2L * m->n2; }

long gbx_work_size(const gbx_model *m)
{
    return off_factors(m) + 4 + 2L * m->n_ord * m->s + 8;
}

/* exp(i k phi) of every order at the angle theta [rad]: (er, ei), n_ord each. */
static void exps(const gbx_model *m, double theta, double *er, double *ei)
{
    double *gr = m->work + 2L * m->n_ord, *gi = gr + m->n_giant;   /* giant steps */
    double *br = gi + m->n_giant, *bi = br + m->L;                 /* baby steps */
    double th = fmod(theta, m->period);
    if (th < 0.0)
        th += m->period;
    double phi = th * m->inv_lcm;
    int k;
    if (m->direct) {
        for (k = 0; k < m->n_ord; k++) {
            double p = m->orders[k] * phi;
            er[k] = cos(p);
            ei[k] = sin(p);
        }
        return;
    }
    for (k = 0; k < m->n_giant; k++) {
        double p = (double)m->L * (double)k * phi;
        gr[k] = cos(p);
        gi[k] = sin(p);
    }
    for (k = 0; k < m->L; k++) {
        double p = (double)k * phi;
        br[k] = cos(p);
        bi[k] = sin(p);
    }
    for (k = 0; k < m->n_ord; k++) {
        int a = m->q_idx[k], b = m->r_idx[k];
        er[k] = gr[a] * br[b] - gi[a] * bi[b];
        ei[k] = gr[a] * bi[b] + gi[a] * br[b];
    }
}

/* The mesh functions from the exponentials of every order: out (n_mesh, 6). */
static void combine(const gbx_model *m, const double *er, const double *ei, double *out)
{
    double *col = m->work + 2L * (m->n_ord + m->L + m->n_giant);     /* n_col values */
    int k, c;
    for (c = 0; c < m->n_col; c++)
        col[c] = 0.0;
    for (k = 0; k < m->n_ord; k++) {
        const double *p = m->P + 2L * k * m->n_col;
        double a = er[k], b = ei[k];
        for (c = 0; c < m->n_col; c++)
            col[c] += p[2 * c] * a - p[2 * c + 1] * b;
    }
    if (m->kind == 0) {
        memcpy(out, col, sizeof(double) * 6 * m->n_mesh);
        return;
    }
    for (c = 0; c < m->n_mesh; c++) {
        double G = col[3 * c], h = col[3 * c + 1], e = col[3 * c + 2], K = m->K[c];
        double a0 = G * K, a1 = (G * h) * K, a2 = (G * h * h + G * G * G * (1.0 / 12.0)) * K;
        double *o = out + 6 * c;
        o[0] = a0; o[1] = a1; o[2] = a2; o[3] = e; o[4] = a0 * e; o[5] = a1 * e;
    }
}

/* The mesh functions at one angle theta [rad]: out (n_mesh, 6). */
static void mesh_values(const gbx_model *m, double theta, double *out)
{
    double *er = m->work, *ei = er + m->n_ord;
    exps(m, theta, er, ei);
    combine(m, er, ei, out);
}

/* Solve A y = b in place (A n x n row-major, overwritten), partial pivoting. 0: singular. */
static int solve(double *A, double *b, int n)
{
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        double best = fabs(A[k * n + k]);
        for (i = k + 1; i < n; i++) {
            double v = fabs(A[i * n + k]);
            if (v > best) { best = v; p = i; }
        }
        if (!(best > 0.0))
            return 0;
        if (p != k) {
            for (j = 0; j < n; j++) {
                double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t;
            }
            double t = b[k]; b[k] = b[p]; b[p] = t;
        }
        double inv = 1.0 / A[k * n + k];
        for (i = k + 1; i < n; i++) {
            double f = A[i * n + k] * inv;
            if (f == 0.0)
                continue;
            for (j = k + 1; j < n; j++)
                A[i * n + j] -= f * A[k * n + j];
            b[i] -= f * b[k];
        }
    }
    for (i = n - 1; i >= 0; i--) {
        double v = b[i];
        for (j = i + 1; j < n; j++)
            v -= A[i * n + j] * b[j];
        b[i] = v / A[i * n + i];
    }
    return 1;
}

/* One sub-step: x (n2) -> x_next (n2). vals (s, n_mesh, 6) at the nodes; mode 0 add, 1 replace.
 * Returns 0 when the stage system is singular. */
static int substep(const gbx_model *m, const double *x, double *x_next, const double *vals,
                   const double *ste, const double *torque, int mode)
{
    const int n2 = m->n2, r = m->r, s = m->s, g = m->g, nm = m->n_mesh, sp = s - 1;
    const int q = sp * r;
    double *w = m->work + off_stage(m);
    double *D = w;                    /* (s, r, 2): per node, per mesh row: the 2 entries */
    double *f = D + (long)s * r * 2;  /* (s, r) forcing at the nodes */
    double *A = f + (long)s * r;      /* (q, q) stage matrix */
    double *z = A + (long)q * q;      /* (q) right side, then z' */
    double *u = z + q;                /* (s r) node inputs */
    double *zx = u + (long)s * r;     /* (r) z_0 */
    int i, j, a, b, k;
    for (j = 0; j < s; j++) {
        for (k = 0; k < nm; k++) {
            const double *v = vals + ((long)j * nm + k) * 6;
            const double *mu = m->means + 6L * k;
            double d0 = v[0] - mu[0], d1 = v[1] - mu[1], d2 = v[2] - mu[2];
            double *Dj = D + ((long)j * r + 2 * k) * 2;
            Dj[0] = d0; Dj[1] = d1;   /* row 2k:   [a0, a1] - means */
            Dj[2] = d1; Dj[3] = d2;   /* row 2k+1: [a1, a2] - means */
            double *fj = f + (long)j * r + 2 * k;
            if (mode == 0) {
                fj[0] = v[4] + v[0] * ste[k];
                fj[1] = v[5] + v[1] * ste[k];
            } else {
                fj[0] = v[0] * ste[k];
                fj[1] = v[1] * ste[k];
            }
        }
    }
    /* z_0 = Cz x, u_0 = -D_0 z_0 + f_0 */
    for (i = 0; i < r; i++) {
        const double *row = m->Cz + (long)i * n2;
        double v = 0.0;
        for (k = 0; k < n2; k++)
            v += row[k] * x[k];
        zx[i] = v;
    }
    for (i = 0; i < r; i += 2) {
        const double *Di = D + (long)i * 2;
        u[i] = f[i] - (Di[0] * zx[i] + Di[1] * zx[i + 1]);
        u[i + 1] = f[i + 1] - (Di[2] * zx[i] + Di[3] * zx[i + 1]);
    }
    /* right side: CzE_i x + G_i0 u_0 + sum_j>=1 G_ij f_j + Gt_i tau;
     * matrix: I + G_ij D_j (blocks i, j >= 1) */
    for (i = 0; i < sp; i++) {
        for (a = 0; a < r; a++) {
            int row = i * r + a;
            const double *ce = m->CzE + ((long)i * r + a) * n2;
            double v = 0.0;
            for (k = 0; k < n2; k++)
                v += ce[k] * x[k];
            const double *Gi0 = m->G + (((long)i * s + 0) * r + a) * r;
            for (b = 0; b < r; b++)
                v += Gi0[b] * u[b];
            for (j = 1; j < s; j++) {
                const double *Gij = m->G + (((long)i * s + j) * r + a) * r;
                const double *fj = f + (long)j * r;
                const double *Dj = D + (long)j * r * 2;
                double *Arow = A + (long)row * q + (long)(j - 1) * r;
                for (b = 0; b < r; b++)
                    v += Gij[b] * fj[b];
                /* (G_ij D_j)[a, c]: D_j is block-diagonal with 2x2 symmetric blocks */
                for (b = 0; b < r; b += 2) {
                    const double *Db = Dj + (long)b * 2;
                    Arow[b] = Gij[b] * Db[0] + Gij[b + 1] * Db[2];
                    Arow[b + 1] = Gij[b] * Db[1] + Gij[b + 1] * Db[3];
                }
            }
            const double *Gti = m->Gt + ((long)i * r + a) * g;
            for (b = 0; b < g; b++)
                v += Gti[b] * torque[b];
            z[row] = v;
            A[(long)row * q + row] += 1.0;
        }
    }
    if (!solve(A, z, q))
        return 0;
    for (j = 1; j < s; j++) {
        const double *zj = z + (long)(j - 1) * r;
        for (i = 0; i < r; i += 2) {
            const double *Di = D + ((long)j * r + i) * 2;
            u[j * r + i] = f[j * r + i] - (Di[0] * zj[i] + Di[1] * zj[i + 1]);
            u[j * r + i + 1] = f[j * r + i + 1] - (Di[2] * zj[i] + Di[3] * zj[i + 1]);
        }
    }
    /* x_next = E x + sum_j H_j u_j + Ht tau */
    for (i = 0; i < n2; i++) {
        const double *Ei = m->E + (long)i * n2;
        double v = 0.0;
        for (k = 0; k < n2; k++)
            v += Ei[k] * x[k];
        for (j = 0; j < s; j++) {
            const double *Hj = m->H + ((long)j * n2 + i) * r;
            const double *uj = u + (long)j * r;
            for (b = 0; b < r; b++)
                v += Hj[b] * uj[b];
        }
        const double *Hti = m->Ht + (long)i * g;
        for (b = 0; b < g; b++)
            v += Hti[b] * torque[b];
        x_next[i] = v;
    }
    return 1;
}

/* Advance over n_steps communication intervals, each of n_sub[k] equal sub-steps.
 *
 * Per interval k (arrays indexed by k):
 *   theta0[k]  angle at the start of the interval [rad] (reduced by the caller or not)
 *   a[k], c[k] theta(tau) = theta0 + tau (a + c tau), tau the time in the interval [s]
 *   hn[k]      sub-step the node times are formed with [s]
 *   n_sub[k]   sub-steps
 *   ste[k * n_mesh ..], torque[k * g ..], mode[k] (0 add, 1 replace)
 * x (n2) is advanced in place; x_out (n_steps, n2) receives the state at the end of each
 * interval and vals_out (n_steps, n_mesh, 6) the mesh functions at its last node (NULL: not
 * stored). Returns the number of intervals completed: n_steps, or k when interval k failed
 * (a singular stage system or a non-finite state; x then holds the state at its start).
 */
long gbx_advance(const gbx_model *m, double *x, long n_steps, const double *theta0,
                 const double *a, const double *c, const double *hn, const long *n_sub,
                 const double *ste, const double *torque, const int *mode,
                 double *x_out, double *vals_out)
{
    const int n2 = m->n2, s = m->s, nm = m->n_mesh;
    double *vals = m->work + off_vals(m);
    double *x0 = m->work + off_states(m), *x1 = x0 + n2;
    double *hdr = m->work + off_factors(m), *fac = hdr + 4;
    double *er = fac + 2L * (s - 1) * m->n_ord, *ei = er + m->n_ord;
    double *nr = m->work, *ni = nr + m->n_ord;
    long k, j;
    int i;
    for (k = 0; k < n_steps; k++) {
        memcpy(x0, x, sizeof(double) * n2);
        for (j = 0; j < n_sub[k]; j++) {
            if (c[k] != 0.0) {               /* a speed ramp: each node at its own angle */
                for (i = 0; i < s; i++) {
                    double tau = ((double)j + m->nodes[i]) * hn[k];
                    double th = theta0[k] + tau * (a[k] + c[k] * tau);
                    mesh_values(m, th, vals + (long)i * nm * 6);
                }
            } else {
                /* a constant speed: the nodes' phase offsets from node 0 are the same every
                 * sub-step, so their factors are kept and the exponentials are formed at one
                 * angle per sub-step (as CoefficientTable.values_shifted does) */
                if (!(hdr[0] == 1.0 && hdr[1] == a[k] && hdr[2] == hn[k])) {
                    for (i = 1; i < s; i++) {
                        double *fr = fac + 2L * (i - 1) * m->n_ord, *fi = fr + m->n_ord;
                        exps(m, a[k] * (m->nodes[i] * hn[k]), fr, fi);
                    }
                    hdr[0] = 1.0; hdr[1] = a[k]; hdr[2] = hn[k];
                }
                double tau = (double)j * hn[k];
                exps(m, theta0[k] + tau * a[k], er, ei);
                combine(m, er, ei, vals);
                for (i = 1; i < s; i++) {
                    const double *fr = fac + 2L * (i - 1) * m->n_ord, *fi = fr + m->n_ord;
                    int o;
                    for (o = 0; o < m->n_ord; o++) {
                        nr[o] = er[o] * fr[o] - ei[o] * fi[o];
                        ni[o] = er[o] * fi[o] + ei[o] * fr[o];
                    }
                    combine(m, nr, ni, vals + (long)i * nm * 6);
                }
            }
            if (!substep(m, x0, x1, vals, ste + (long)k * nm, torque + (long)k * m->g, mode[k]))
                return k;
            memcpy(x0, x1, sizeof(double) * n2);
        }
        double sum = 0.0;
        for (i = 0; i < n2; i++)
            sum += x0[i];
        if (!isfinite(sum))
            return k;
        memcpy(x, x0, sizeof(double) * n2);
        if (x_out)
            memcpy(x_out + k * n2, x, sizeof(double) * n2);
        if (vals_out)
            memcpy(vals_out + k * nm * 6, vals + (long)(s - 1) * nm * 6, sizeof(double) * nm * 6);
    }
    return n_steps;
}

/* The mesh functions at n angles: out (n, n_mesh, 6) (for tests and the outputs). */
void gbx_values(const gbx_model *m, long n, const double *theta, double *out)
{
    long k;
    for (k = 0; k < n; k++)
        mesh_values(m, theta[k], out + k * m->n_mesh * 6);
}

/* w = [W q; W q'] of k states x (k, n2) into w (k, 2 r): the deflections of the mesh rows and
 * their rates. The one order of summation of every output path of a kernel run (the stepper's
 * outputs, the blocks a run log derives, the FMU's native step), so they agree bit for bit. */
void gbx_mesh_w(const gbx_model *m, long k, const double *x, double *w)
{
    const int r = m->r, n = m->n2 / 2;
    long p;
    int i, j;
    for (p = 0; p < k; p++) {
        const double *q = x + p * m->n2, *qd = q + n;
        double *wp = w + p * 2 * r;
        for (i = 0; i < r; i++) {
            const double *Wi = m->W + (long)i * n;
            double v = 0.0, vd = 0.0;
            for (j = 0; j < n; j++) {
                v += Wi[j] * q[j];
                vd += Wi[j] * qd[j];
            }
            wp[i] = v;
            wp[r + i] = vd;
        }
    }
}

/* One interval with every argument in one buffer (the per-step call of an FMU: one pointer
 * to convert instead of twelve):
 *   io = [theta0, a, c, hn, n_sub, mode, ste (n_mesh), torque (g), x (n2), vals (n_mesh 6),
 *         w (2 r)]
 * x is advanced in place, vals receives the mesh functions at the last node and w the mesh
 * rows' deflections [W q; W q'] of the new x. Returns 1, or 0 when the interval failed (x, vals
 * and w then unchanged). */
long gbx_step(const gbx_model *m, double *io)
{
    long n_sub = (long)io[4];
    int mode = (int)io[5];
    double *ste = io + 6, *torque = ste + m->n_mesh, *x = torque + m->g;
    double *vals = x + m->n2;
    long ok = gbx_advance(m, x, 1, io, io + 1, io + 2, io + 3, &n_sub, ste, torque, &mode, NULL,
                          vals);
    if (ok == 1)
        gbx_mesh_w(m, 1, x, vals + 6 * m->n_mesh);
    return ok;
}

/* ---------------------------------------------------------------------------------------------
 * The native step of an FMU (gearbox/transient/step_lane.py): doStep, getReal and setReal of
 * the usual kind served in C, without the host calling into Python.
 *
 * Python fills the lane from the stepper at a point it reached itself and arms it; the FMU's
 * native layer then calls gbx_lane_step / gbx_lane_get / gbx_lane_set, each of which returns 0
 * when it served the call exactly as the Python path would have (the same checks, the same
 * floating-point operations in the same order, so the same bits) and 1 when Python must serve
 * it: a step size, time or speed it has no sub-step matrices for, an input it does not own, a
 * value that is refused, a failing or diverging step. A call that returns 1 changes nothing
 * but scratch (the argument header of the kernel call).
 * ------------------------------------------------------------------------------------------- */
#define GBX_LANE_VERSION 4
#define GBX_LANE_HOT 8

typedef struct {                 /* one interval of the stepper's hot table */
    const gbx_model *model;
    double dt, ulp, period, hn, hs;
    long n_sub, ns;
    double speed;                /* the speed [Hz] it was taken at (matrices that depend on it) */
} gbx_hot;

typedef struct {
    long version;                /* GBX_LANE_VERSION */
    long n2, n_mesh, g, n_gear_dof, n_out, n_vr, mode, n_hot;
    gbx_hot hot[GBX_LANE_HOT];
    double t, theta, max_deflection, last_step;
    long steps, rhs;             /* the stepper's counters: sub-steps, node evaluations */
    long advanced;               /* steps made here since armed */
    const double *cd;            /* (n_mesh,) damping ratio c_d of each mesh [s] */
    const long *slot;            /* value reference -> output k >= 0, input i as -2 - i, -1 */
    double *io;                  /* the gbx_step buffer: the state lives in it */
    double *backup;              /* x, vals, w before a step (restored when it is refused) */
    double *inputs;              /* speed [Hz], torque of each gear [N m], STE of each mesh [m] */
    double *out;                 /* the FMU's outputs at t */
    double *held;                /* the inputs held over the last step (those of the point) */
    /* the run log's points (NULL: no log): a ring of log_cap rows of log_width doubles,
     *   [t, theta, clock, wall, steps, rhs, held inputs (1 + g + n_mesh), x (n2),
     *    (dte, force) of each mesh]
     * clock: CLOCK_MONOTONIC at the end of the step [s] (Python's perf_counter), wall: the
     * step's time [s]. One writer (the step), one reader at a time (gbx_lane_take, under the
     * run log's lock): head and tail move with release stores and are read with acquire loads */
    double *log;
    long log_cap, log_width, log_head, log_tail;
    /* a new speed: the sub-step count of the stepper (FastStepper.substeps) and the slave's
     * budget (gearbox_fmu.py _substeps, MAX_SUBSTEPS) from these; speed_free = 1 when the
     * sub-step matrices do not depend on the speed (no gyroscopic term), else a step needs an
     * interval taken at the held speed itself; |speed| <= speed_max (the slave's check) */
    long speed_free, max_substeps;
    double max_step, max_phase_step, rate, speed_max;
} gbx_lane;

long gbx_lane_version(void) { return GBX_LANE_VERSION; }

/* CLOCK_MONOTONIC [s]: the clock of Python's time.perf_counter on Linux. */
static double monotonic(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* x % y of Python floats (y > 0: the result in [0, y)). */
static double py_mod(double x, double y)
{
    double r = fmod(x, y);
    if (r != 0.0) {
        if ((y < 0.0) != (r < 0.0))
            r += y;
    } else {
        r = copysign(0.0, y);
    }
    return r;
}

/* math.ulp of Python. */
static double py_ulp(double x)
{
    x = fabs(x);
    if (isnan(x) || isinf(x))
        return x;
    double up = nextafter(x, INFINITY);
    if (isinf(up))
        return x - nextafter(x, -INFINITY);
    return up - x;
}

/* The FMU's outputs from the lane's state: theta, q and q' of the gears, then (dte, force) of
 * each mesh: dte = w0 q - e, force = a0 dte + a1 w1 q + c_d (a0 w0 q' + a1 w1 q'). */
static void lane_outputs(gbx_lane *L)
{
    const long nm = L->n_mesh, n = L->n2 / 2, G = L->n_gear_dof, r = 2 * nm;
    const double *x = L->io + 6 + nm + L->g, *vals = x + L->n2, *w = vals + 6 * nm;
    const double *ste = L->inputs + 1 + L->g;
    double *out = L->out;
    long k;
    out[0] = L->theta;
    memcpy(out + 1, x, sizeof(double) * G);
    memcpy(out + 1 + G, x + n, sizeof(double) * G);
    for (k = 0; k < nm; k++) {
        const double *v = vals + 6 * k;
        double e = ste[k] + (L->mode == 0 ? v[3] : 0.0);
        double d = w[2 * k] - e;
        double a0 = v[0], a1 = v[1];
        out[1 + 2 * G + 2 * k] = d;
        out[2 + 2 * G + 2 * k] = a0 * d + a1 * w[2 * k + 1]
                                 + L->cd[k] * (a0 * w[r + 2 * k] + a1 * w[r + 2 * k + 1]);
    }
}

/* doStep(t, h): the checks of the Python path (a finite h > 0, t the FMU's time within
 * 1e-9 relative), the interval's sub-steps from the hot table, the kernel, the divergence
 * guard |w0 q| <= max_deflection, theta by the trapezoid rule of the held speed. */
long gbx_lane_step(gbx_lane *L, double t, double h)
{
    if (!(isfinite(h) && h > 0.0) || !isfinite(t))
        return 1;
    if (fabs(t - L->t) > 1e-9 * fmax(1.0, fabs(L->t)))
        return 1;
    double t1 = t + h, dt = t1 - L->t;
    if (!(dt > 0.0) || !isfinite(t1))
        return 1;
    const double PI = 3.141592653589793, s = L->inputs[0];
    /* the slave's budget: n = h / max_step, or the phase-step rule's count (whichever is
     * larger), at most max_substeps */
    double nb = h / L->max_step;
    if (L->rate > 0) {
        double v = h * 2.0 * PI * fabs(s) * L->rate / L->max_phase_step;
        if (v > nb)
            nb = v;
    }
    if (!isfinite(nb) || ceil(nb) > (double)L->max_substeps)
        return 1;
    /* the stepper's sub-steps: h <= max_step and <= max_phase_step of the highest harmonic,
     * less a slack of the end time's rounding (FastStepper.substeps) */
    double f = fabs(s), hmax = L->max_step, u = py_ulp(t1);
    if (f * L->rate > 0) {
        double v = L->max_phase_step / (2.0 * PI * f * L->rate);
        if (v < hmax)
            hmax = v;
    }
    double nf = ceil((dt - (1e-12 * dt + 4.0 * u)) / hmax);
    if (!(nf < 1e9))
        return 1;
    long n_sub = nf < 1.0 ? 1 : (long)nf;
    const gbx_hot *e = NULL;
    long i;
    for (i = 0; i < L->n_hot; i++) {
        const gbx_hot *c = &L->hot[i];
        if (c->dt == dt && c->ulp == u && c->n_sub == n_sub
            && (L->speed_free || memcmp(&c->speed, &s, sizeof s) == 0)) {
            e = c;
            break;
        }
    }
    if (e == NULL)
        return 1;
    const long nm = L->n_mesh, g = L->g, seg = L->n2 + 10 * nm;
    double *io = L->io, *x = io + 6 + nm + g, *w = x + L->n2 + 6 * nm;
    io[0] = py_mod(L->theta, e->period);
    io[1] = 2.0 * PI * s;        /* a, c of FastStepper._step_impl at a held speed */
    io[2] = 0.0;
    io[3] = e->hn;
    io[4] = (double)e->n_sub;
    io[5] = (double)L->mode;
    memcpy(io + 6, L->inputs + 1 + g, sizeof(double) * nm);
    memcpy(io + 6 + nm, L->inputs + 1, sizeof(double) * g);
    long head = 0;
    if (L->log != NULL) {
        head = L->log_head;
        if (head - __atomic_load_n(&L->log_tail, __ATOMIC_ACQUIRE) >= L->log_cap)
            return 1;                /* the log's ring is full: Python writes it */
    }
    double t_start = L->log != NULL ? monotonic() : 0.0;
    memcpy(L->backup, x, sizeof(double) * seg);
    if (gbx_step(e->model, io) != 1)
        return 1;
    for (i = 0; i < nm; i++)
        if (fabs(w[2 * i]) > L->max_deflection) {
            memcpy(x, L->backup, sizeof(double) * seg);
            return 1;
        }
    L->theta = L->theta + PI * dt * (s + s);
    L->t = t1;
    L->steps += e->n_sub;
    L->rhs += e->ns;
    L->last_step = e->hs;
    L->advanced += 1;
    memcpy(L->held, L->inputs, sizeof(double) * (1 + g + nm));
    lane_outputs(L);
    if (L->log != NULL) {
        const long n_in = 1 + g + nm, G = L->n_gear_dof;
        double *row = L->log + (head % L->log_cap) * L->log_width;
        double now = monotonic();
        row[0] = L->t; row[1] = L->theta; row[2] = now; row[3] = now - t_start;
        row[4] = (double)L->steps; row[5] = (double)L->rhs;
        memcpy(row + 6, L->held, sizeof(double) * n_in);
        memcpy(row + 6 + n_in, x, sizeof(double) * L->n2);
        memcpy(row + 6 + n_in + L->n2, L->out + 1 + 2 * G, sizeof(double) * 2 * nm);
        __atomic_store_n(&L->log_head, head + 1, __ATOMIC_RELEASE);
    }
    return 0;
}

/* Move up to max logged rows, oldest first, into out (max rows of log_width); returns how
 * many. One caller at a time (the run log's lock), from any thread. */
long gbx_lane_take(gbx_lane *L, double *out, long max)
{
    if (L->log == NULL)
        return 0;
    long tail = L->log_tail, head = __atomic_load_n(&L->log_head, __ATOMIC_ACQUIRE);
    long k = head - tail < max ? head - tail : max, i;
    for (i = 0; i < k; i++)
        memcpy(out + i * L->log_width, L->log + ((tail + i) % L->log_cap) * L->log_width,
               sizeof(double) * L->log_width);
    __atomic_store_n(&L->log_tail, tail + k, __ATOMIC_RELEASE);
    return k;
}

/* getReal of outputs and inputs. */
long gbx_lane_get(const gbx_lane *L, const unsigned int *vr, size_t n, double *value)
{
    size_t i;
    for (i = 0; i < n; i++) {
        long s = vr[i] < (unsigned long)L->n_vr ? L->slot[vr[i]] : -1;
        if (s == -1)
            return 1;
        value[i] = s >= 0 ? L->out[s] : L->inputs[-2 - s];
    }
    return 0;
}

/* setReal of inputs: finite torques and STEs, and a finite speed within speed_max (with
 * speed-dependent matrices: the speed it was armed with). All or nothing. */
long gbx_lane_set(gbx_lane *L, const unsigned int *vr, size_t n, const double *value)
{
    size_t i;
    for (i = 0; i < n; i++) {
        long s = vr[i] < (unsigned long)L->n_vr ? L->slot[vr[i]] : -1;
        if (s > -2 || !isfinite(value[i]))
            return 1;
        if (s == -2 && (L->speed_free ? fabs(value[i]) > L->speed_max
                                      : memcmp(&value[i], &L->inputs[0], sizeof(double)) != 0))
            return 1;
    }
    for (i = 0; i < n; i++)
        L->inputs[-2 - L->slot[vr[i]]] = value[i];
    return 0;
}
