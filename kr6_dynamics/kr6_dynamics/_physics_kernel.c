/* The physics step of sim_robot in C: Featherstone's articulated-body algorithm (ABA) and
 * recursive Newton-Euler (RNEA) for a serial chain of revolute joints about their local
 * z axes, with armature, and the fixed step of kr6_dynamics.physics.PhysicsStepper
 * (drive saturation, speed limiter, semi-implicit Euler or RK4, end-stop substeps) and
 * its computed-torque servo, operation for operation as physics.py does them with
 * Pinocchio.
 *
 * Why: sim_robot runs 1,000 steps per second; in Python each step is some twenty numpy
 * calls and two Pinocchio calls around a few microseconds of arithmetic, and its physics
 * thread was the largest share of the idle stack's CPU (bench/bench_motion.py; one step
 * in C and in Python: bench/bench_dynamics_core.py, "physics step").
 *
 * Chain(constants, state, drive): constants a float64 array in the order of
 * PhysicsStepper._kernel_constants (per joint the placement in its parent joint's frame
 * at q = 0: R row-major, p; the spatial inertia's mass, centre of mass and rotational
 * inertia about it; armature; then gravity, limits, drive and end-stop constants);
 * state the float64 (12,) array [q; v] and drive the float64 (6,) array the steps
 * write (held, with their buffers, for the life of the Chain).
 * Agreement with Pinocchio's aba and rnea: kr6_dynamics/test/test_physics_kernel.py.
 *
 * Also the joint_trajectory_controller's per-step sampling (evaluate, track_steps): the
 * Python of TrajectoryController.reference_at cost sim_robot some 23 us per step at
 * 1 kHz while a trajectory runs (bench/bench_motion.py, the milling program's CPU);
 * track_steps runs the steps that need no decision of Python, with the same operations
 * (the sampler evaluates through the same evaluate; compiled without FMA contraction),
 * so its steps equal the Python path's bit for bit (kr6_dynamics/test/test_native_tracking.py).
 * And pack_state, sim_robot's /joint_states as CDR bytes in one call: filling a JointState
 * and letting rclpy convert it cost twice a raw publish's time at each 4 ms wake-up,
 * most of it in the cold caches that a wake-up finds (bench/bench_motion.py, idle).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#define N 6
#define N_CONSTANTS (N * (12 + 13 + 1) + 3 + 6 * N + 6)

typedef struct {
    PyObject_HEAD
    double R0[N][9], p[N][3];       /* joint placement in the parent joint frame, q = 0 */
    double I[N][36];                /* spatial inertia [lin; ang] in the joint frame */
    double arm[N], g[3];
    double q_min[N], q_max[N], tau_max[N], inv_v_max[N], k[N], d[N];
    double speed_start, speed_full;
    int substeps, rk4, saturate, end_stops;
    Py_buffer xbuf, dbuf;
    double *x, *drive;
    int have_x, have_d;
    int beyond;
} Chain;

/* -- small vector algebra ------------------------------------------------------------ */

static inline void cross(const double *a, const double *b, double *out)
{
    double x = a[1] * b[2] - a[2] * b[1];
    double y = a[2] * b[0] - a[0] * b[2];
    double z = a[0] * b[1] - a[1] * b[0];
    out[0] = x; out[1] = y; out[2] = z;
}

/* out = R^T v (R row-major 3x3) */
static inline void mulT(const double *R, const double *v, double *out)
{
    double x = R[0] * v[0] + R[3] * v[1] + R[6] * v[2];
    double y = R[1] * v[0] + R[4] * v[1] + R[7] * v[2];
    double z = R[2] * v[0] + R[5] * v[1] + R[8] * v[2];
    out[0] = x; out[1] = y; out[2] = z;
}

/* out = R v */
static inline void mul(const double *R, const double *v, double *out)
{
    double x = R[0] * v[0] + R[1] * v[1] + R[2] * v[2];
    double y = R[3] * v[0] + R[4] * v[1] + R[5] * v[2];
    double z = R[6] * v[0] + R[7] * v[1] + R[8] * v[2];
    out[0] = x; out[1] = y; out[2] = z;
}

/* Rotation of joint i at angle q: R0_i Rz(q). */
static void joint_rotation(const Chain *c, int i, double q, double *R)
{
    const double *A = c->R0[i];
    double cq = cos(q), sq = sin(q);
    for (int r = 0; r < 3; r++) {
        double a0 = A[3 * r], a1 = A[3 * r + 1];
        R[3 * r] = a0 * cq + a1 * sq;
        R[3 * r + 1] = a1 * cq - a0 * sq;
        R[3 * r + 2] = A[3 * r + 2];
    }
}

/* Motion [lin; ang] of the parent, expressed in child frame (R, p): X m. */
static inline void motion_to_child(const double *R, const double *p, const double *m,
                                   double *out)
{
    double t[3];
    cross(m + 3, p, t);                      /* w x p */
    t[0] += m[0]; t[1] += m[1]; t[2] += m[2];
    mulT(R, t, out);
    mulT(R, m + 3, out + 3);
}

/* Force [f; n] of the child, expressed in the parent frame: X^T f. */
static inline void force_to_parent(const double *R, const double *p, const double *f,
                                   double *out)
{
    double Rf[3], Rn[3], pxRf[3];
    mul(R, f, Rf);
    mul(R, f + 3, Rn);
    cross(p, Rf, pxRf);
    out[0] = Rf[0]; out[1] = Rf[1]; out[2] = Rf[2];
    out[3] = Rn[0] + pxRf[0]; out[4] = Rn[1] + pxRf[1]; out[5] = Rn[2] + pxRf[2];
}

static inline void mat6_vec(const double *M, const double *v, double *out)
{
    for (int r = 0; r < 6; r++) {
        const double *row = M + 6 * r;
        out[r] = row[0] * v[0] + row[1] * v[1] + row[2] * v[2] + row[3] * v[3]
                 + row[4] * v[4] + row[5] * v[5];
    }
}

/* Motion-force cross product v x* h. */
static inline void cross_force(const double *v, const double *h, double *out)
{
    double a[3], b[3], c[3];
    cross(v + 3, h, a);                      /* w x f */
    cross(v + 3, h + 3, b);                  /* w x n */
    cross(v, h, c);                          /* v x f */
    out[0] = a[0]; out[1] = a[1]; out[2] = a[2];
    out[3] = b[0] + c[0]; out[4] = b[1] + c[1]; out[5] = b[2] + c[2];
}

/* The motion transform X (6x6, row-major) from the parent frame to child frame (R, p):
 * [[R^T, -R^T [p]x], [0, R^T]]. */
static void motion_transform(const double *R, const double *p, double *X)
{
    memset(X, 0, 36 * sizeof(double));
    for (int r = 0; r < 3; r++)
        for (int col = 0; col < 3; col++) {
            double rt = R[3 * col + r];      /* (R^T)[r][col] */
            X[6 * r + col] = rt;
            X[6 * (r + 3) + col + 3] = rt;
        }
    /* -R^T [p]x: [p]x = [[0, -p2, p1], [p2, 0, -p0], [-p1, p0, 0]] */
    double px[9] = {0.0, -p[2], p[1], p[2], 0.0, -p[0], -p[1], p[0], 0.0};
    for (int r = 0; r < 3; r++)
        for (int col = 0; col < 3; col++) {
            double s = 0.0;
            for (int m = 0; m < 3; m++)
                s += R[3 * m + r] * px[3 * m + col];
            X[6 * r + col + 3] = -s;
        }
}

/* -- the algorithms ------------------------------------------------------------------ */

/* tau = RNEA(q, v, a) + armature * a (Pinocchio's rnea). */
static void rnea(const Chain *c, const double *q, const double *v, const double *a,
                 double *tau)
{
    double R[N][9], f[N][6];
    double vp[6] = {0}, ap[6] = {-c->g[0], -c->g[1], -c->g[2], 0.0, 0.0, 0.0};
    for (int i = 0; i < N; i++) {
        joint_rotation(c, i, q[i], R[i]);
        double vi[6], ai[6], h[6], Ia[6], b[6];
        motion_to_child(R[i], c->p[i], vp, vi);
        vi[5] += v[i];
        motion_to_child(R[i], c->p[i], ap, ai);
        /* + v_i x (S qd) + S qdd, S = [0; ez] */
        ai[0] += vi[1] * v[i];
        ai[1] -= vi[0] * v[i];
        ai[3] += vi[4] * v[i];
        ai[4] -= vi[3] * v[i];
        ai[5] += a[i];
        mat6_vec(c->I[i], vi, h);
        mat6_vec(c->I[i], ai, Ia);
        cross_force(vi, h, b);
        for (int r = 0; r < 6; r++) {
            f[i][r] = Ia[r] + b[r];
            vp[r] = vi[r];
            ap[r] = ai[r];
        }
    }
    for (int i = N - 1; i >= 0; i--) {
        tau[i] = f[i][5] + c->arm[i] * a[i];
        if (i > 0) {
            double fp[6];
            force_to_parent(R[i], c->p[i], f[i], fp);
            for (int r = 0; r < 6; r++)
                f[i - 1][r] += fp[r];
        }
    }
}

/* a = ABA(q, v, tau) with armature (Pinocchio's aba). */
static void aba(const Chain *c, const double *q, const double *v, const double *tau,
                double *acc)
{
    double R[N][9], cb[N][6], IA[N][36], pA[N][6], U[N][6], D[N], u[N];
    double vp[6] = {0};
    for (int i = 0; i < N; i++) {
        joint_rotation(c, i, q[i], R[i]);
        double vi[6], h[6];
        motion_to_child(R[i], c->p[i], vp, vi);
        vi[5] += v[i];
        /* c_i = v_i x (S qd) */
        cb[i][0] = vi[1] * v[i];
        cb[i][1] = -vi[0] * v[i];
        cb[i][2] = 0.0;
        cb[i][3] = vi[4] * v[i];
        cb[i][4] = -vi[3] * v[i];
        cb[i][5] = 0.0;
        memcpy(IA[i], c->I[i], sizeof(IA[i]));
        mat6_vec(c->I[i], vi, h);
        cross_force(vi, h, pA[i]);
        memcpy(vp, vi, sizeof(vp));
    }
    for (int i = N - 1; i >= 0; i--) {
        for (int r = 0; r < 6; r++)
            U[i][r] = IA[i][6 * r + 5];
        D[i] = U[i][5] + c->arm[i];
        u[i] = tau[i] - pA[i][5];
        if (i == 0)
            break;
        double Ia[36], pa[6], Iac[6], X[36], T[36], fp[6];
        double inv_d = 1.0 / D[i];
        for (int r = 0; r < 6; r++)
            for (int col = 0; col < 6; col++)
                Ia[6 * r + col] = IA[i][6 * r + col] - U[i][r] * U[i][col] * inv_d;
        mat6_vec(Ia, cb[i], Iac);
        for (int r = 0; r < 6; r++)
            pa[r] = pA[i][r] + Iac[r] + U[i][r] * (u[i] * inv_d);
        motion_transform(R[i], c->p[i], X);
        /* IA_parent += X^T Ia X */
        for (int r = 0; r < 6; r++)
            for (int col = 0; col < 6; col++) {
                double s = 0.0;
                for (int m = 0; m < 6; m++)
                    s += Ia[6 * r + m] * X[6 * m + col];
                T[6 * r + col] = s;
            }
        for (int r = 0; r < 6; r++)
            for (int col = 0; col < 6; col++) {
                double s = 0.0;
                for (int m = 0; m < 6; m++)
                    s += X[6 * m + r] * T[6 * m + col];
                IA[i - 1][6 * r + col] += s;
            }
        force_to_parent(R[i], c->p[i], pa, fp);
        for (int r = 0; r < 6; r++)
            pA[i - 1][r] += fp[r];
    }
    double ap[6] = {-c->g[0], -c->g[1], -c->g[2], 0.0, 0.0, 0.0};
    for (int i = 0; i < N; i++) {
        double ai[6];
        motion_to_child(R[i], c->p[i], ap, ai);
        for (int r = 0; r < 6; r++)
            ai[r] += cb[i][r];
        double Ua = U[i][0] * ai[0] + U[i][1] * ai[1] + U[i][2] * ai[2] + U[i][3] * ai[3]
                    + U[i][4] * ai[4] + U[i][5] * ai[5];
        acc[i] = (u[i] - Ua) / D[i];
        ai[5] += acc[i];
        memcpy(ap, ai, sizeof(ap));
    }
}

/* -- the step (PhysicsStepper.step_unchecked) ---------------------------------------- */

static int beyond_limits(const Chain *c, const double *q)
{
    for (int i = 0; i < N; i++)
        if (q[i] > c->q_max[i] || q[i] < c->q_min[i])
            return 1;
    return 0;
}

/* Accelerations under the drive torque, plus the end-stop torques when contact. */
static void accelerations(const Chain *c, const double *q, const double *v, int contact,
                          double *a)
{
    if (!contact) {
        aba(c, q, v, c->drive, a);
        return;
    }
    double tau[N];
    for (int i = 0; i < N; i++) {
        tau[i] = c->drive[i];
        if (q[i] > c->q_max[i]) {
            double t = -c->k[i] * (q[i] - c->q_max[i]) - c->d[i] * v[i];
            tau[i] += t < 0.0 ? t : 0.0;
        } else if (q[i] < c->q_min[i]) {
            double t = -c->k[i] * (q[i] - c->q_min[i]) - c->d[i] * v[i];
            tau[i] += t > 0.0 ? t : 0.0;
        }
    }
    aba(c, q, v, tau, a);
}

static void integrate(const Chain *c, double h, int contact)
{
    double *x = c->x;
    if (!c->rk4) {
        double a[N];
        accelerations(c, x, x + N, contact, a);
        for (int i = 0; i < N; i++)
            x[N + i] += a[i] * h;
        for (int i = 0; i < N; i++)
            x[i] += x[N + i] * h;
        return;
    }
    /* rows [q_i; v_i; a_i] as in FixedStepIntegrator.bind */
    double k1[2 * N], k2[2 * N], k3[2 * N], k4[2 * N], s[2 * N];
    for (int i = 0; i < N; i++)
        k1[i] = x[N + i];
    accelerations(c, x, x + N, contact, k1 + N);
    for (int i = 0; i < 2 * N; i++)
        s[i] = k1[i] * (0.5 * h) + x[i];
    for (int i = 0; i < N; i++)
        k2[i] = s[N + i];
    accelerations(c, s, s + N, contact, k2 + N);
    for (int i = 0; i < 2 * N; i++)
        s[i] = k2[i] * (0.5 * h) + x[i];
    for (int i = 0; i < N; i++)
        k3[i] = s[N + i];
    accelerations(c, s, s + N, contact, k3 + N);
    for (int i = 0; i < 2 * N; i++)
        s[i] = k3[i] * h + x[i];
    for (int i = 0; i < N; i++)
        k4[i] = s[N + i];
    accelerations(c, s, s + N, contact, k4 + N);
    double w = h / 6.0;
    for (int i = 0; i < 2 * N; i++) {
        double k = (k2[i] + k3[i]) * 2.0;
        k = k + k1[i];
        k = k + k4[i];
        x[i] = x[i] + k * w;
    }
}

/* One step holding the commanded torque tau: 0 or 1 (ends beyond a limit), -1 if the
 * state did not stay finite (state restored). */
static int step(Chain *c, const double *tau, double dt)
{
    double *x = c->x, *drive = c->drive;
    if (c->saturate) {
        double speed_max = 0.0, speed[N];
        for (int i = 0; i < N; i++) {
            double t = tau[i];
            if (t > c->tau_max[i])
                t = c->tau_max[i];
            if (t < -c->tau_max[i])
                t = -c->tau_max[i];
            drive[i] = t;
            speed[i] = fabs(x[N + i]) * c->inv_v_max[i];
            if (speed[i] > speed_max)
                speed_max = speed[i];
        }
        if (speed_max > c->speed_start)
            for (int i = 0; i < N; i++) {
                if (!(speed[i] > c->speed_start))
                    continue;
                double share = (speed[i] - c->speed_start) / (c->speed_full - c->speed_start);
                if (share > 1.0)
                    share = 1.0;
                double brake = share * c->tau_max[i];
                /* Python's min(drive, -brake) and max(drive, brake) */
                if (x[N + i] > 0)
                    drive[i] = -brake < drive[i] ? -brake : drive[i];
                else
                    drive[i] = brake > drive[i] ? brake : drive[i];
            }
    } else {
        memcpy(drive, tau, N * sizeof(double));
    }
    double saved[2 * N];
    memcpy(saved, x, sizeof(saved));
    int beyond;
    double h = dt / c->substeps;
    if (!c->end_stops) {
        integrate(c, dt, 0);
        beyond = beyond_limits(c, x);
    } else if (c->beyond) {
        for (int s = 0; s < c->substeps; s++)
            integrate(c, h, 1);
        beyond = beyond_limits(c, x);
    } else {
        integrate(c, dt, 0);
        beyond = beyond_limits(c, x);
        if (beyond) {
            memcpy(x, saved, sizeof(saved));
            for (int s = 0; s < c->substeps; s++)
                integrate(c, h, 1);
            beyond = beyond_limits(c, x);
        }
    }
    for (int i = 0; i < 2 * N; i++)
        if (!isfinite(x[i])) {
            memcpy(x, saved, sizeof(saved));
            return -1;
        }
    c->beyond = beyond;
    return beyond;
}

/* Computed torque (sim_robot's servo): tau = RNEA(q, v, a_ref + kp (q_ref - q) + kd (v_ref
 * - v)) + tau_ff, gains (12,) = [kp; kd] per joint. */
static void servo(const Chain *c, const double *ref_qv, const double *ref_a,
                  const double *tau_ff, const double *gains, double *tau)
{
    const double *x = c->x;
    double e[2 * N], a_cmd[N];
    for (int i = 0; i < 2 * N; i++)
        e[i] = (ref_qv[i] - x[i]) * gains[i];
    for (int i = 0; i < N; i++)
        a_cmd[i] = (ref_a ? ref_a[i] + e[i] : e[i]) + e[N + i];
    rnea(c, x, x + N, a_cmd, tau);
    if (tau_ff)
        for (int i = 0; i < N; i++)
            tau[i] += tau_ff[i];
}

/* -- the joint_trajectory_controller's sampling ------------------------------------------ */

#define PACKED (4 * N)                  /* [q; v; a; tau_ff] */
#define MATRIX (6 * PACKED)             /* a segment's (6, 24) power-basis matrix */

/* packed = sum_p s^p matrix[p] by Horner's rule (TrajectorySampler._evaluate). */
static void evaluate(double s, const double *matrix, double *packed)
{
    for (int j = 0; j < PACKED; j++) {
        double y = matrix[5 * PACKED + j];
        for (int p = 4; p >= 0; p--)
            y = y * s + matrix[p * PACKED + j];
        packed[j] = y;
    }
}

/* Python's min(max(x, 0.0), hi) for floats. */
static inline double clamp_s(double x, double hi)
{
    double m = 0.0 > x ? 0.0 : x;
    return hi < m ? hi : m;
}

typedef struct {
    double t0, dt, start, seg_t0, t_stop;
    long steps0, k, chunk_first, n_points, n_chunk;
    const double *times, *matrix, *chunk_t0, *chunk, *limits, *tol, *gains;
    double *packed;
} Track;

/* Steps of TrajectoryController.reference_at + servo_steps(1) while no step needs its
 * Python: stops before a step that would start a queued trajectory (t >= t_stop), finish
 * the trajectory, enter a segment outside the chunk, violate a path tolerance or
 * diverge. Returns the steps run; tr->k the segment, *clamped the clamped references. */
static long track(Chain *c, Track *tr, long count, long *clamped, int *result)
{
    const double *x = c->x, *times = tr->times;
    double tau[N];
    long done = 0;
    *clamped = 0;
    *result = c->beyond;
    while (done < count) {
        double t = tr->t0 + (double)(tr->steps0 + done) * tr->dt;
        if (t >= tr->t_stop)
            break;
        double local = t - tr->start;
        if (local >= times[tr->n_points - 1])
            break;
        long k = tr->k;
        if (local < (k > 0 ? times[k - 1] : -INFINITY))
            break;
        while (local >= times[k])
            k++;
        if (k != tr->k) {
            long j = k - tr->chunk_first;
            if (j < 0 || j >= tr->n_chunk)
                break;
            tr->k = k;
            tr->seg_t0 = tr->chunk_t0[j];
            tr->matrix = tr->chunk + j * MATRIX;
        }
        double *ref = tr->packed;
        evaluate(clamp_s(t - tr->seg_t0, tr->start + times[k] - tr->seg_t0), tr->matrix, ref);
        if (tr->tol) {
            int bad = 0;
            for (int i = 0; i < 2 * N; i++)
                bad |= tr->tol[i] > 0.0 && fabs(ref[i] - x[i]) > tr->tol[i];
            if (bad)
                break;
        }
        const double *q_min = tr->limits, *q_max = tr->limits + N;
        int out = 0;
        for (int i = 0; i < N; i++)
            out |= ref[i] < q_min[i] || ref[i] > q_max[i];
        if (out) {
            for (int i = 0; i < N; i++)
                ref[i] = ref[i] < q_min[i] ? q_min[i] : (ref[i] > q_max[i] ? q_max[i] : ref[i]);
            ++*clamped;
        }
        servo(c, ref, ref + 2 * N, ref + 3 * N, tr->gains, tau);
        int r = step(c, tau, tr->dt);
        if (r < 0)
            break;
        *result = r;
        done++;
    }
    return done;
}

/* -- Python ---------------------------------------------------------------------------- */

/* A C-contiguous float64 buffer of any length; *n its number of values. */
static int get_array(PyObject *obj, Py_buffer *view, Py_ssize_t *n, int writable,
                     const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->itemsize != sizeof(double) || !view->format || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "%s: expected a contiguous float64 array", what);
        PyBuffer_Release(view);
        return -1;
    }
    *n = view->len / (Py_ssize_t)sizeof(double);
    return 0;
}

/* A C-contiguous float64 buffer of exactly n values (writable if asked). */
static int get_buffer(PyObject *obj, Py_buffer *view, Py_ssize_t n, int writable,
                      const char *what)
{
    Py_ssize_t len;
    if (get_array(obj, view, &len, writable, what) < 0)
        return -1;
    if (len != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected a contiguous float64 array of %zd "
                     "values", what, n);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static int Chain_init(Chain *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"constants", "state", "drive", NULL};
    PyObject *seq, *state, *drive;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOO", keywords, &seq, &state, &drive))
        return -1;
    double c[N_CONSTANTS];
    Py_buffer cb, xb, db;
    if (get_buffer(seq, &cb, N_CONSTANTS, 0, "constants") < 0)
        return -1;
    memcpy(c, cb.buf, sizeof(c));
    PyBuffer_Release(&cb);
    if (get_buffer(state, &xb, 2 * N, 1, "state") < 0)
        return -1;
    if (get_buffer(drive, &db, N, 1, "drive") < 0) {
        PyBuffer_Release(&xb);
        return -1;
    }
    int k = 0;
    for (int i = 0; i < N; i++) {
        for (int j = 0; j < 9; j++) self->R0[i][j] = c[k++];
        for (int j = 0; j < 3; j++) self->p[i][j] = c[k++];
        double m = c[k++], cx = c[k++], cy = c[k++], cz = c[k++], Ic[9];
        for (int j = 0; j < 9; j++) Ic[j] = c[k++];
        /* [[m 1, -m [c]x], [m [c]x, Ic - m [c]x [c]x]] */
        double cxm[9] = {0.0, -cz, cy, cz, 0.0, -cx, -cy, cx, 0.0};
        double *I = self->I[i];
        memset(I, 0, sizeof(self->I[i]));
        for (int r = 0; r < 3; r++) {
            I[6 * r + r] = m;
            for (int col = 0; col < 3; col++) {
                I[6 * r + col + 3] = -m * cxm[3 * r + col];
                I[6 * (r + 3) + col] = m * cxm[3 * r + col];
                double s = 0.0;
                for (int q = 0; q < 3; q++)
                    s += cxm[3 * r + q] * cxm[3 * q + col];
                I[6 * (r + 3) + col + 3] = Ic[3 * r + col] - m * s;
            }
        }
        self->arm[i] = c[k++];
    }
    for (int j = 0; j < 3; j++) self->g[j] = c[k++];
    for (int i = 0; i < N; i++) self->q_min[i] = c[k++];
    for (int i = 0; i < N; i++) self->q_max[i] = c[k++];
    for (int i = 0; i < N; i++) self->tau_max[i] = c[k++];
    for (int i = 0; i < N; i++) self->inv_v_max[i] = c[k++];
    for (int i = 0; i < N; i++) self->k[i] = c[k++];
    for (int i = 0; i < N; i++) self->d[i] = c[k++];
    self->speed_start = c[k++];
    self->speed_full = c[k++];
    self->substeps = (int)c[k++];
    self->rk4 = c[k++] != 0.0;
    self->saturate = c[k++] != 0.0;
    self->end_stops = c[k++] != 0.0;
    if (self->substeps < 1) {
        PyErr_SetString(PyExc_ValueError, "constants: contact substeps must be >= 1");
        PyBuffer_Release(&xb);
        PyBuffer_Release(&db);
        return -1;
    }
    if (self->have_x)
        PyBuffer_Release(&self->xbuf);
    if (self->have_d)
        PyBuffer_Release(&self->dbuf);
    self->xbuf = xb;
    self->dbuf = db;
    self->have_x = self->have_d = 1;
    self->x = (double *)xb.buf;
    self->drive = (double *)db.buf;
    self->beyond = beyond_limits(self, self->x);
    return 0;
}

static void Chain_dealloc(Chain *self)
{
    if (self->have_x)
        PyBuffer_Release(&self->xbuf);
    if (self->have_d)
        PyBuffer_Release(&self->dbuf);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int ready(Chain *self)
{
    if (!self->have_x) {
        PyErr_SetString(PyExc_RuntimeError, "Chain not initialised");
        return 0;
    }
    return 1;
}

/* Run fn on (in1, in2, in3) -> out, all float64 buffers of 6. */
static PyObject *three_to_one(Chain *self, PyObject *const *args, Py_ssize_t nargs,
                              void (*fn)(const Chain *, const double *, const double *,
                                         const double *, double *), const char *name)
{
    if (!ready(self))
        return NULL;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "%s: expected 4 arrays (3 in, 1 out)", name);
        return NULL;
    }
    Py_buffer b[4];
    for (int j = 0; j < 4; j++)
        if (get_buffer(args[j], &b[j], N, j == 3, name) < 0) {
            for (int i = 0; i < j; i++)
                PyBuffer_Release(&b[i]);
            return NULL;
        }
    fn(self, b[0].buf, b[1].buf, b[2].buf, b[3].buf);
    for (int j = 0; j < 4; j++)
        PyBuffer_Release(&b[j]);
    Py_RETURN_NONE;
}

static PyObject *Chain_aba(Chain *self, PyObject *const *args, Py_ssize_t nargs)
{
    return three_to_one(self, args, nargs, aba, "aba");
}

static PyObject *Chain_rnea(Chain *self, PyObject *const *args, Py_ssize_t nargs)
{
    return three_to_one(self, args, nargs, rnea, "rnea");
}

/* step(tau, dt) -> 0/1 (beyond a limit after the step) or -1 (diverged, state kept). */
static PyObject *Chain_step(Chain *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready(self))
        return NULL;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(tau, dt)");
        return NULL;
    }
    double dt = PyFloat_AsDouble(args[1]);
    if (dt == -1.0 && PyErr_Occurred())
        return NULL;
    Py_buffer b;
    if (get_buffer(args[0], &b, N, 0, "tau") < 0)
        return NULL;
    double tau[N];
    memcpy(tau, b.buf, sizeof(tau));
    PyBuffer_Release(&b);
    return PyLong_FromLong(step(self, tau, dt));
}

/* servo_steps(count, ref_qv, ref_a or None, tau_ff or None, gains, dt) -> (steps run,
 * last result): ``count`` servo steps toward a constant reference; stops early at a
 * divergence (result -1). */
static PyObject *Chain_servo_steps(Chain *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready(self))
        return NULL;
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError,
                        "servo_steps(count, ref_qv, ref_a, tau_ff, gains, dt)");
        return NULL;
    }
    long count = PyLong_AsLong(args[0]);
    if (count == -1 && PyErr_Occurred())
        return NULL;
    double dt = PyFloat_AsDouble(args[5]);
    if (dt == -1.0 && PyErr_Occurred())
        return NULL;
    Py_buffer b[4];
    const Py_ssize_t sizes[4] = {2 * N, N, N, 2 * N};
    const char *names[4] = {"ref_qv", "ref_a", "tau_ff", "gains"};
    PyObject *objs[4] = {args[1], args[2], args[3], args[4]};
    int have[4] = {0, 0, 0, 0};
    for (int j = 0; j < 4; j++) {
        if (objs[j] == Py_None && (j == 1 || j == 2))
            continue;
        if (get_buffer(objs[j], &b[j], sizes[j], 0, names[j]) < 0) {
            for (int i = 0; i < j; i++)
                if (have[i])
                    PyBuffer_Release(&b[i]);
            return NULL;
        }
        have[j] = 1;
    }
    double ref_qv[2 * N], gains[2 * N], ref_a[N], tau_ff[N], tau[N];
    memcpy(ref_qv, b[0].buf, sizeof(ref_qv));
    memcpy(gains, b[3].buf, sizeof(gains));
    if (have[1])
        memcpy(ref_a, b[1].buf, sizeof(ref_a));
    if (have[2])
        memcpy(tau_ff, b[2].buf, sizeof(tau_ff));
    for (int j = 0; j < 4; j++)
        if (have[j])
            PyBuffer_Release(&b[j]);
    long done = 0;
    int result = self->beyond;
    while (done < count) {
        servo(self, ref_qv, have[1] ? ref_a : NULL, have[2] ? tau_ff : NULL, gains, tau);
        result = step(self, tau, dt);
        if (result < 0)
            break;
        done++;
    }
    return Py_BuildValue("(li)", done, result);
}

/* evaluate(s, matrix, out): the reference [q; v; a; tau_ff] (24,) at s (s) into the
 * segment, from its (6, 24) power-basis matrix. */
static PyObject *kernel_evaluate(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    (void)module;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "evaluate(s, matrix, out)");
        return NULL;
    }
    double s = PyFloat_AsDouble(args[0]);
    if (s == -1.0 && PyErr_Occurred())
        return NULL;
    Py_buffer m, o;
    if (get_buffer(args[1], &m, MATRIX, 0, "matrix") < 0)
        return NULL;
    if (get_buffer(args[2], &o, PACKED, 1, "out") < 0) {
        PyBuffer_Release(&m);
        return NULL;
    }
    evaluate(s, m.buf, o.buf);
    PyBuffer_Release(&m);
    PyBuffer_Release(&o);
    Py_RETURN_NONE;
}

/* pack_state(buf, offsets, seconds, x, drive): a CDR sensor_msgs/JointState template
 * (bytearray, this host's byte order) filled in place: header.stamp of ``seconds`` (as
 * kr6_description.ros.conversions.seconds_to_time: floor, nanoseconds rounded half to
 * even) and position, velocity, effort from x = [q; v] (12,) and drive (6,); offsets
 * (stamp, position, velocity, effort) in bytes. */
static PyObject *kernel_pack_state(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    (void)module;
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError, "pack_state(buf, offsets, seconds, x, drive)");
        return NULL;
    }
    Py_ssize_t off[4];
    if (!PyArg_ParseTuple(args[1], "nnnn", &off[0], &off[1], &off[2], &off[3]))
        return NULL;
    double seconds = PyFloat_AsDouble(args[2]);
    if (seconds == -1.0 && PyErr_Occurred())
        return NULL;
    if (!(seconds >= 0.0 && seconds < 2147483647.0)) {
        PyErr_Format(PyExc_ValueError, "pack_state: stamp %g s out of range", seconds);
        return NULL;
    }
    Py_buffer out, x, drive;
    if (PyObject_GetBuffer(args[0], &out, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (get_buffer(args[3], &x, 2 * N, 0, "x") < 0) {
        PyBuffer_Release(&out);
        return NULL;
    }
    if (get_buffer(args[4], &drive, N, 0, "drive") < 0) {
        PyBuffer_Release(&x);
        PyBuffer_Release(&out);
        return NULL;
    }
    const Py_ssize_t size[4] = {8, N * 8, N * 8, N * 8};
    int ok = 1;
    for (int j = 0; j < 4; j++)
        ok &= off[j] >= 0 && off[j] + size[j] <= out.len;
    if (ok) {
        char *b = out.buf;
        double whole = floor(seconds);
        int32_t sec = (int32_t)whole;
        double ns = nearbyint((seconds - whole) * 1e9);
        uint32_t nanosec;
        if (ns >= 1e9) {
            sec += 1;
            nanosec = (uint32_t)(ns - 1e9);
        } else {
            nanosec = (uint32_t)ns;
        }
        memcpy(b + off[0], &sec, 4);
        memcpy(b + off[0] + 4, &nanosec, 4);
        memcpy(b + off[1], x.buf, N * 8);
        memcpy(b + off[2], (const double *)x.buf + N, N * 8);
        memcpy(b + off[3], drive.buf, N * 8);
    } else {
        PyErr_SetString(PyExc_ValueError, "pack_state: an offset lies outside the buffer");
    }
    PyBuffer_Release(&drive);
    PyBuffer_Release(&x);
    PyBuffer_Release(&out);
    if (!ok)
        return NULL;
    Py_RETURN_NONE;
}

/* track_steps(count, t0, steps0, dt, start, times, k, seg_t0, matrix, chunk_first,
 * chunk_t0, chunk, packed, limits, tol or None, t_stop, gains) -> (steps run, segment,
 * clamped references, last step's result): see track(). */
static PyObject *Chain_track_steps(Chain *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready(self))
        return NULL;
    if (nargs != 17) {
        PyErr_SetString(PyExc_TypeError, "track_steps(count, t0, steps0, dt, start, times, "
                        "k, seg_t0, matrix, chunk_first, chunk_t0, chunk, packed, limits, "
                        "tol, t_stop, gains)");
        return NULL;
    }
    Track tr;
    long count = PyLong_AsLong(args[0]);
    tr.t0 = PyFloat_AsDouble(args[1]);
    tr.steps0 = PyLong_AsLong(args[2]);
    tr.dt = PyFloat_AsDouble(args[3]);
    tr.start = PyFloat_AsDouble(args[4]);
    tr.k = PyLong_AsLong(args[6]);
    tr.seg_t0 = PyFloat_AsDouble(args[7]);
    tr.chunk_first = PyLong_AsLong(args[9]);
    tr.t_stop = PyFloat_AsDouble(args[15]);
    if (PyErr_Occurred())
        return NULL;
    /* times, matrix, chunk_t0, chunk, packed, limits, tol, gains */
    const int at[8] = {5, 8, 10, 11, 12, 13, 14, 16};
    const char *names[8] = {"times", "matrix", "chunk_t0", "chunk", "packed", "limits",
                            "tol", "gains"};
    const Py_ssize_t want[8] = {-1, MATRIX, -1, -1, PACKED, 2 * N, 2 * N, 2 * N};
    Py_buffer b[8];
    Py_ssize_t len[8];
    int have[8] = {0};
    int ok = 1;
    for (int j = 0; j < 8 && ok; j++) {
        if (j == 6 && args[at[j]] == Py_None)
            continue;
        len[j] = want[j];
        if ((want[j] < 0 ? get_array(args[at[j]], &b[j], &len[j], j == 4, names[j])
                         : get_buffer(args[at[j]], &b[j], want[j], j == 4, names[j])) < 0) {
            ok = 0;
            break;
        }
        have[j] = 1;
    }
    if (ok && (len[3] != len[2] * MATRIX || tr.k < 0 || tr.k >= len[0] || len[0] < 1)) {
        PyErr_SetString(PyExc_ValueError, "track_steps: chunk, chunk_t0, times or k do not "
                        "fit together");
        ok = 0;
    }
    PyObject *value = NULL;
    if (ok) {
        tr.times = b[0].buf;
        tr.n_points = len[0];
        tr.matrix = b[1].buf;
        tr.chunk_t0 = b[2].buf;
        tr.n_chunk = len[2];
        tr.chunk = b[3].buf;
        tr.packed = b[4].buf;
        tr.limits = b[5].buf;
        tr.tol = have[6] ? b[6].buf : NULL;
        tr.gains = b[7].buf;
        long clamped;
        int result;
        long done = track(self, &tr, count, &clamped, &result);
        value = Py_BuildValue("(llli)", done, tr.k, clamped, result);
    }
    for (int j = 0; j < 8; j++)
        if (have[j])
            PyBuffer_Release(&b[j]);
    return value;
}

static PyObject *Chain_set_beyond(Chain *self, PyObject *arg)
{
    int flag = PyObject_IsTrue(arg);
    if (flag < 0)
        return NULL;
    self->beyond = flag;
    Py_RETURN_NONE;
}

static PyMethodDef Chain_methods[] = {
    {"aba", (PyCFunction)(void (*)(void))Chain_aba, METH_FASTCALL,
     "aba(q, v, tau, out): joint accelerations (rad/s^2) into out, as pinocchio.aba."},
    {"rnea", (PyCFunction)(void (*)(void))Chain_rnea, METH_FASTCALL,
     "rnea(q, v, a, out): joint torques (N*m) into out, as pinocchio.rnea."},
    {"step", (PyCFunction)(void (*)(void))Chain_step, METH_FASTCALL,
     "step(tau, dt) -> 1 if the state ends beyond a limit, 0 if not, -1 if it diverged "
     "(state restored): PhysicsStepper.step_unchecked without friction or wrench."},
    {"servo_steps", (PyCFunction)(void (*)(void))Chain_servo_steps, METH_FASTCALL,
     "servo_steps(count, ref_qv, ref_a, tau_ff, gains, dt) -> (steps run, last step's "
     "result): computed-torque steps toward a constant reference."},
    {"track_steps", (PyCFunction)(void (*)(void))Chain_track_steps, METH_FASTCALL,
     "track_steps(count, t0, steps0, dt, start, times, k, seg_t0, matrix, chunk_first, "
     "chunk_t0, chunk, packed, limits, tol, t_stop, gains) -> (steps run, segment, "
     "clamped references, last step's result): the trajectory controller's steps that "
     "need no Python."},
    {"set_beyond", (PyCFunction)Chain_set_beyond, METH_O,
     "set_beyond(flag): whether the state is beyond a limit (after a reset)."},
    {NULL, NULL, 0, NULL}
};

static PyTypeObject ChainType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "kr6_dynamics._physics_kernel.Chain",
    .tp_doc = "The KR 6-2's physics step (constants from PhysicsStepper).",
    .tp_basicsize = sizeof(Chain),
    .tp_itemsize = 0,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Chain_init,
    .tp_dealloc = (destructor)Chain_dealloc,
    .tp_methods = Chain_methods,
};

static PyMethodDef module_methods[] = {
    {"evaluate", (PyCFunction)(void (*)(void))kernel_evaluate, METH_FASTCALL,
     "evaluate(s, matrix, out): [q; v; a; tau_ff] (24,) at s from a segment's (6, 24) "
     "power-basis matrix (Horner), into out."},
    {"pack_state", (PyCFunction)(void (*)(void))kernel_pack_state, METH_FASTCALL,
     "pack_state(buf, offsets, seconds, x, drive): stamp, positions, velocities and "
     "efforts into a CDR JointState template, in place."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef physics_module = {
    .m_base = PyModuleDef_HEAD_INIT,
    .m_name = "_physics_kernel",
    .m_doc = "ABA, RNEA, the fixed physics step of kr6_dynamics.physics and the "
             "trajectory controller's sampling in C.",
    .m_size = -1,
    .m_methods = module_methods,
};

PyMODINIT_FUNC PyInit__physics_kernel(void)
{
    PyObject *m = PyType_Ready(&ChainType) < 0 ? NULL : PyModule_Create(&physics_module);
    if (m && PyModule_AddType(m, &ChainType) < 0)
        Py_CLEAR(m);
    return m;
}
