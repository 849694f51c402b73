/* The single-pose IK's inner loops in C: ScalarSolver.entries_reference (the branch
 * enumeration, kr6_kinematics/ik.py, thesis section 3.6) operation for operation, and
 * ScalarSolver.solutions_reference (the IKSolution objects of the sorted entries).
 *
 * Why: in Python these two were four fifths of a single IK call and a third of the
 * MoveIt-typed /compute_ik's handler, whose p50 target is 1.25x a canned-response server
 * (bench/bench_moveit.py). bench/bench_kinematics_core.py prints, in one run, the
 * enumeration in C and in Python ("IK branch enumeration") and the IK single call with
 * the C kernel and with the Python formulation. Results are bit-identical to the Python
 * reference: the same IEEE operations in the same order (built with -ffp-contract=off
 * and -fno-builtin, so that no multiply-add is fused and sin/cos/atan2/asin are glibc's,
 * as in Python's math module), checked by kr6_kinematics/test/test_ik_kernel.py.
 *
 * Kernel(constants, solution_type, branches, rows) holds the geometry, limits and
 * tolerances (ScalarSolver builds it). Kernel.entries(X_BF, target, tool, seed,
 * include_out_of_limits) returns what entries_reference returns: ([(out_of_limits,
 * distance, branch, q, residual m, residual rad), ...], out_of_reach_by,
 * singularities, number of reachable branches); Kernel.solutions(sorted entries) what
 * solutions_reference returns.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define N_CONSTANTS 69

typedef struct {
    PyObject_HEAD
    double o[6], w[6], lo_t[6], hi_t[6], lo[6], hi[6];
    double d1, a1, a2, a3, d4, d6, L;
    double reach_max, reach_min, k_scale, k_offset, cos_phi, sin_phi;
    double shoulder_tol, elbow_tol, wrist_tol, reach_tol, inv_two_sqrt2;
    double pi, two_pi;
    int tool_kind;
    double X_FT[12];
    /* solutions(): the IKSolution type, its six slot descriptors (q, within_limits,
     * branch, distance_to_seed, residual_translation, residual_rotation), the branch
     * names and rows(bytes) -> read-only (n, 6) float array. */
    PyTypeObject *solution_type;
    PyObject *slots[6];
    PyObject *branches;
    PyObject *rows;
} Kernel;

static const char *const SLOT_NAMES[6] = {"q", "within_limits", "branch", "distance_to_seed",
                                          "residual_translation", "residual_rotation"};

static PyObject *s_shoulder, *s_elbow, *s_wrist;

/* Read n floats from the sequence obj into out; -1 with an exception set on error. */
static int read_floats(PyObject *obj, double *out, Py_ssize_t n, const char *what)
{
    PyObject *fast = PySequence_Fast(obj, "expected a sequence of floats");
    if (!fast) {
        PyErr_Format(PyExc_TypeError, "%s: expected a sequence of %zd floats", what, n);
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, n,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(fast);
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

/* Kernel(constants, solution_type, branches, rows): constants a sequence of 69 floats in
 * the order of ScalarSolver.kernel_constants; solution_type the slotted IKSolution class,
 * branches the 8 branch names, rows a callable bytes -> read-only (n, 6) float array
 * (the three for solutions()). */
static int Kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"constants", "solution_type", "branches", "rows", NULL};
    PyObject *seq, *type, *branches, *rows;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO!O!O", keywords, &seq, &PyType_Type,
                                     &type, &PyTuple_Type, &branches, &rows))
        return -1;
    if (PyTuple_GET_SIZE(branches) != 8) {
        PyErr_SetString(PyExc_ValueError, "branches: expected the 8 branch names");
        return -1;
    }
    if (!PyCallable_Check(rows)) {
        PyErr_SetString(PyExc_TypeError, "rows: expected a callable bytes -> (n, 6) array");
        return -1;
    }
    double c[N_CONSTANTS];
    if (read_floats(seq, c, N_CONSTANTS, "constants") < 0)
        return -1;
    PyObject *slots[6];
    for (int j = 0; j < 6; j++) {
        slots[j] = PyObject_GetAttrString(type, SLOT_NAMES[j]);
        if (!slots[j] || !Py_TYPE(slots[j])->tp_descr_set) {
            if (slots[j])
                PyErr_Format(PyExc_TypeError, "solution_type: '%s' is not a slot",
                             SLOT_NAMES[j]);
            for (int i = 0; i <= j; i++)
                Py_XDECREF(slots[i]);
            return -1;
        }
    }
    int k = 0;
    for (int j = 0; j < 6; j++) self->o[j] = c[k++];
    for (int j = 0; j < 6; j++) self->w[j] = c[k++];
    for (int j = 0; j < 6; j++) self->lo_t[j] = c[k++];
    for (int j = 0; j < 6; j++) self->hi_t[j] = c[k++];
    for (int j = 0; j < 6; j++) self->lo[j] = c[k++];
    for (int j = 0; j < 6; j++) self->hi[j] = c[k++];
    self->d1 = c[k++]; self->a1 = c[k++]; self->a2 = c[k++]; self->a3 = c[k++];
    self->d4 = c[k++]; self->d6 = c[k++]; self->L = c[k++];
    self->reach_max = c[k++]; self->reach_min = c[k++];
    self->k_scale = c[k++]; self->k_offset = c[k++];
    self->cos_phi = c[k++]; self->sin_phi = c[k++];
    self->shoulder_tol = c[k++]; self->elbow_tol = c[k++]; self->wrist_tol = c[k++];
    self->reach_tol = c[k++]; self->inv_two_sqrt2 = c[k++];
    self->pi = c[k++]; self->two_pi = c[k++];
    self->tool_kind = (int)c[k++];
    for (int j = 0; j < 12; j++) self->X_FT[j] = c[k++];
    Py_INCREF(type);
    Py_XSETREF(self->solution_type, (PyTypeObject *)type);
    for (int j = 0; j < 6; j++)
        Py_XSETREF(self->slots[j], slots[j]);
    Py_INCREF(branches);
    Py_XSETREF(self->branches, branches);
    Py_INCREF(rows);
    Py_XSETREF(self->rows, rows);
    if (k != N_CONSTANTS) {
        PyErr_SetString(PyExc_SystemError, "_ik_kernel: constant count mismatch");
        return -1;
    }
    return 0;
}

/* Python's min(max(q, lo), hi) on floats. */
static inline double clamp(double q, double lo, double hi)
{
    double m = lo > q ? lo : q;
    return hi < m ? hi : m;
}

static inline double wrap(const Kernel *k, double q)
{
    return q > k->pi ? q - k->two_pi : (q <= -k->pi ? q + k->two_pi : q);
}

/* The weighted squared distance of a joint value q to its seed value. */
static inline double cost(double weight, double q, double seed)
{
    return weight * (q - seed) * (q - seed);
}

/* The one value q of a joint a singularity fixes: x[0] = q, f[0] = its cost; returns 1. */
static int only(double q, double seed, double weight, double *x, double *f)
{
    x[0] = q;
    f[0] = cost(weight, q, seed);
    return 1;
}

/* _turns: (q + 2 pi n, weighted squared distance) for n = -1, 0, 1 within joint j's
 * limits (tolerance values clamped onto the limit); returns the count (<= 3). */
static int turns(const Kernel *k, int j, double q, double seed, double *x, double *f)
{
    double lo_t = k->lo_t[j], hi_t = k->hi_t[j], w = k->w[j], lo = k->lo[j], hi = k->hi[j];
    double cand[3] = {q - k->two_pi, q, q + k->two_pi};
    int n = 0;
    for (int i = 0; i < 3; i++) {
        double y = cand[i];
        if (lo_t <= y && y <= hi_t) {
            x[n] = y;
            f[n] = cost(w, y, seed);
            n++;
        }
    }
    if (n && (x[0] < lo || x[n - 1] > hi)) {
        for (int i = 0; i < n; i++) {
            double y = clamp(x[i], lo, hi);
            x[i] = y;
            f[i] = cost(w, y, seed);
        }
    }
    return n;
}

/* ScalarSolver._residual: (translation m, rotation rad) of the FK of DH angles t
 * against the 12-value target. */
static void residual(const Kernel *k, double t1, double t2, double t3, double t4,
                     double t5, double t6, const double *T, int tool, double *rt,
                     double *rr)
{
    double c1 = cos(t1), s1 = sin(t1), c2 = cos(t2), s2 = sin(t2);
    double c23 = cos(t2 + t3), s23 = sin(t2 + t3), c4 = cos(t4), s4 = sin(t4);
    double c5 = cos(t5), s5 = sin(t5), c6 = cos(t6), s6 = sin(t6);
    double c4c5 = c4 * c5, s4c5 = s4 * c5;
    double r00 = c4c5 * c6 - s4 * s6, r01 = c4c5 * s6 + s4 * c6, r02 = -c4 * s5;
    double r10 = s4c5 * c6 + c4 * s6, r11 = s4c5 * s6 - c4 * c6, r12 = -s4 * s5;
    double r20 = -s5 * c6, r21 = -s5 * s6;
    double m00 = c23 * r00 + s23 * r20, m01 = c23 * r01 + s23 * r21;
    double m02 = c23 * r02 - s23 * c5;
    double m10 = s23 * r00 - c23 * r20, m11 = s23 * r01 - c23 * r21;
    double m12 = s23 * r02 + c23 * c5;
    double R02 = c1 * m02 - s1 * r12, R12 = s1 * m02 + c1 * r12;
    double rho = k->a1 + k->a2 * c2 + k->a3 * c23 + k->d4 * s23;
    double d6 = k->d6;
    double X[12] = {c1 * m00 - s1 * r10, c1 * m01 - s1 * r11, R02, c1 * rho - d6 * R02,
                    s1 * m00 + c1 * r10, s1 * m01 + c1 * r11, R12, s1 * rho - d6 * R12,
                    -m10, -m11, -m12,
                    k->d1 - (k->a2 * s2 + k->a3 * s23 - k->d4 * c23) + d6 * m12};
    if (tool && k->tool_kind) {          /* fk.compose(X, X_FT, tool_kind) */
        const double *F = k->X_FT;
        double tx = F[3], ty = F[7], tz = F[11];
        double px = X[3] + X[0] * tx + X[1] * ty + X[2] * tz;
        double py = X[7] + X[4] * tx + X[5] * ty + X[6] * tz;
        double pz = X[11] + X[8] * tx + X[9] * ty + X[10] * tz;
        X[3] = px; X[7] = py; X[11] = pz;
        if (k->tool_kind != 1) {
            for (int row = 0; row < 3; row++) {
                double a0 = X[4 * row], a1 = X[4 * row + 1], a2 = X[4 * row + 2];
                X[4 * row] = a0 * F[0] + a1 * F[4] + a2 * F[8];
                X[4 * row + 1] = a0 * F[1] + a1 * F[5] + a2 * F[9];
                X[4 * row + 2] = a0 * F[2] + a1 * F[6] + a2 * F[10];
            }
        }
    }
    double dx = X[3] - T[3], dy = X[7] - T[7], dz = X[11] - T[11];
    double e0 = X[0] - T[0], e1 = X[1] - T[1], e2 = X[2] - T[2];
    double e4 = X[4] - T[4], e5 = X[5] - T[5], e6 = X[6] - T[6];
    double e8 = X[8] - T[8], e9 = X[9] - T[9], e10 = X[10] - T[10];
    double frob = sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e4 * e4 + e5 * e5 + e6 * e6
                       + e8 * e8 + e9 * e9 + e10 * e10);
    double s = k->inv_two_sqrt2 * frob;
    *rt = sqrt(dx * dx + dy * dy + dz * dz);
    *rr = 2.0 * asin(s < 1.0 ? s : 1.0);
}

/* Append (out_of_limits, distance, branch, (q1..q6), rt, rr) to list; -1 on error. */
static int append_entry(PyObject *list, int out_of_limits, double distance, int branch,
                        const double *q, double rt, double rr)
{
    PyObject *qt = Py_BuildValue("(dddddd)", q[0], q[1], q[2], q[3], q[4], q[5]);
    if (!qt)
        return -1;
    PyObject *entry = Py_BuildValue("(OdiNdd)", out_of_limits ? Py_True : Py_False,
                                    distance, branch, qt, rt, rr);
    if (!entry)
        return -1;
    int status = PyList_Append(list, entry);
    Py_DECREF(entry);
    return status;
}

static PyObject *Kernel_entries(Kernel *k, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 5) {
        PyErr_SetString(PyExc_TypeError,
                        "entries(X_BF, target, tool, seed, include_out_of_limits)");
        return NULL;
    }
    double X[12], T[12], s[6];
    if (read_floats(args[0], X, 12, "X_BF") < 0 || read_floats(args[1], T, 12, "target") < 0
        || read_floats(args[3], s, 6, "seed") < 0)
        return NULL;
    int tool = PyObject_IsTrue(args[2]);
    int include = PyObject_IsTrue(args[4]);
    if (tool < 0 || include < 0)
        return NULL;

    const double *o = k->o, *w = k->w, *lo_t = k->lo_t, *hi_t = k->hi_t;
    const double *lo = k->lo, *hi = k->hi;
    const double pi = k->pi, two_pi = k->two_pi;
    double r00 = X[0], r01 = X[1], r02 = X[2], px = X[3], r10 = X[4], r11 = X[5];
    double r12 = X[6], py = X[7], r20 = X[8], r21 = X[9], r22 = X[10], pz = X[11];
    double d6 = k->d6;
    double xw = px + d6 * r02, yw = py + d6 * r12, zw = pz + d6 * r22;
    int shoulder_singular = sqrt(xw * xw + yw * yw) <= k->shoulder_tol;
    double t1 = shoulder_singular ? clamp(s[0], lo[0], hi[0]) + o[0] : atan2(yw, xw);
    double c1 = cos(t1), sn1 = sin(t1);
    double rho = c1 * xw + sn1 * yw;
    double v = k->d1 - zw;
    double a00 = c1 * r00 + sn1 * r10, a01 = c1 * r01 + sn1 * r11, a02 = c1 * r02 + sn1 * r12;
    double a10 = c1 * r10 - sn1 * r00, a11 = c1 * r11 - sn1 * r01, a12 = c1 * r12 - sn1 * r02;
    double L = k->L, a2 = k->a2, cphi = k->cos_phi, sphi = k->sin_phi;
    double q4_seed = clamp(s[3], lo[3], hi[3]);
    double excess = INFINITY;
    int n_branches = 0, elbow_singular = 0, wrist_singular = 0;
    PyObject *entries = PyList_New(0);
    if (!entries)
        return NULL;

    for (int back = 0; back < 2; back++) {
        double sgn = back ? -1.0 : 1.0;
        double u = sgn * rho - k->a1;
        double D2 = u * u + v * v;
        double D = sqrt(D2);
        if (D > k->reach_max + k->reach_tol) {
            double e = D - k->reach_max;
            excess = e < excess ? e : excess;
            continue;
        }
        if (D < k->reach_min - k->reach_tol) {
            double e = k->reach_min - D;
            excess = e < excess ? e : excess;
            continue;
        }
        double z = (D2 - k->k_offset) * k->k_scale;
        double m = z > -1.0 ? z : -1.0;
        double K = m < 1.0 ? m : 1.0;
        double sq = sqrt(1.0 - K * K);
        elbow_singular = elbow_singular || sq < k->elbow_tol;
        double t1k = back ? t1 + pi : t1;
        double q1, x1[3], f1[3];
        int n1;
        if (shoulder_singular && !back) {
            q1 = clamp(s[0], lo[0], hi[0]);
            n1 = only(q1, s[0], w[0], x1, f1);
        } else {
            q1 = wrap(k, t1k - o[0]);
            n1 = turns(k, 0, q1, s[0], x1, f1);
        }
        double gk = a2 + L * K;
        for (int down = 0; down < 2; down++) {
            n_branches += 2;
            double spsi = down ? -sgn * sq : sgn * sq;
            double h = L * spsi;
            double y2 = v * gk - u * h, x2 = u * gk + v * h;
            double t2 = atan2(y2, x2);
            double c3 = cphi * K - sphi * spsi, sn3 = sphi * K + cphi * spsi;
            double t3 = atan2(sn3, c3);
            double q2 = wrap(k, t2 - o[1]), q3 = wrap(k, t3 - o[2]);
            int arm_ok = n1 > 0 && lo_t[1] <= q2 && q2 <= hi_t[1]
                         && lo_t[2] <= q3 && q3 <= hi_t[2];
            if (!(arm_ok || include))
                continue;
            if (arm_ok) {
                q2 = q2 < lo[1] ? lo[1] : (q2 > hi[1] ? hi[1] : q2);
                q3 = q3 < lo[2] ? lo[2] : (q3 > hi[2] ? hi[2] : q3);
            }
            double f23 = cost(w[1], q2, s[1]) + cost(w[2], q3, s[2]);
            double n = sqrt(x2 * x2 + y2 * y2);
            double c2 = x2 / n, sn2 = y2 / n;
            double c23 = c2 * c3 - sn2 * sn3, s23 = sn2 * c3 + c2 * sn3;
            double C = sgn * c23, S = sgn * s23;
            double w00 = C * a00 - s23 * r20, w01 = C * a01 - s23 * r21;
            double w02 = C * a02 - s23 * r22;
            double w10 = sgn * a10, w11 = sgn * a11, w12 = sgn * a12;
            double c5 = -(S * a02 + c23 * r22);
            double sn5 = sqrt(w02 * w02 + w12 * w12);
            double t5 = atan2(sn5, c5);
            int wrist_here = sn5 <= k->wrist_tol;
            double t4 = wrist_here ? q4_seed + o[3] : atan2(-w12, -w02);
            double t6;
            if (c5 >= 0.0)
                t6 = atan2(w10 + w01, w00 - w11) - t4;
            else
                t6 = t4 - atan2(w01 - w10, -(w00 + w11));
            if (wrist_here) {
                wrist_singular = 1;
                n_branches -= 1;
            }
            int b = 4 * back + 2 * down;
            int have_residual = 0;
            double rt = 0.0, rr = 0.0;
            int n_flips = wrist_here ? 1 : 2;
            for (int flip = 0; flip < n_flips; flip++) {
                double t4f = flip ? t4 + pi : t4;
                double t5f = flip ? -t5 : t5;
                double t6f = flip ? t6 + pi : t6;
                double q5 = wrap(k, t5f - o[4]);
                int within = arm_ok && lo_t[4] <= q5 && q5 <= hi_t[4];
                if (within || include) {
                    if (within)
                        q5 = q5 < lo[4] ? lo[4] : (q5 > hi[4] ? hi[4] : q5);
                    double q6 = t6f - o[5];
                    while (q6 > pi)
                        q6 -= two_pi;
                    while (q6 <= -pi)
                        q6 += two_pi;
                    double q4, x4[3], f4[3], x6[3], f6[3];
                    int n4;
                    if (wrist_here) {
                        q4 = q4_seed;
                        n4 = only(q4, s[3], w[3], x4, f4);
                    } else {
                        q4 = wrap(k, t4f - o[3]);
                        n4 = turns(k, 3, q4, s[3], x4, f4);
                    }
                    int n6 = turns(k, 5, q6, s[5], x6, f6);
                    within = within && n4 > 0 && n6 > 0;
                    if (!have_residual) {
                        residual(k, t1k, t2, t3, t4, t5, t6, T, tool, &rt, &rr);
                        have_residual = 1;
                    }
                    double f235 = f23 + cost(w[4], q5, s[4]);
                    if (within) {
                        for (int i1 = 0; i1 < n1; i1++)
                            for (int i4 = 0; i4 < n4; i4++)
                                for (int i6 = 0; i6 < n6; i6++) {
                                    double q[6] = {x1[i1], q2, q3, x4[i4], q5, x6[i6]};
                                    if (append_entry(entries, 0,
                                                     sqrt(f235 + f1[i1] + f4[i4] + f6[i6]),
                                                     b, q, rt, rr) < 0)
                                        goto fail;
                                }
                    } else {
                        double d16 = (cost(w[0], q1, s[0]) + cost(w[3], q4, s[3])
                                      + cost(w[5], q6, s[5]));
                        double q[6] = {q1, q2, q3, q4, q5, q6};
                        if (append_entry(entries, 1, sqrt(f235 + d16), b, q, rt, rr) < 0)
                            goto fail;
                    }
                }
                b += 1;
            }
        }
    }
    PyObject *singular = PyTuple_New(shoulder_singular + elbow_singular + wrist_singular);
    if (!singular)
        goto fail;
    Py_ssize_t i = 0;
    if (shoulder_singular) {
        Py_INCREF(s_shoulder);
        PyTuple_SET_ITEM(singular, i++, s_shoulder);
    }
    if (elbow_singular) {
        Py_INCREF(s_elbow);
        PyTuple_SET_ITEM(singular, i++, s_elbow);
    }
    if (wrist_singular) {
        Py_INCREF(s_wrist);
        PyTuple_SET_ITEM(singular, i++, s_wrist);
    }
    return Py_BuildValue("(NdNi)", entries, n_branches ? 0.0 : excess, singular, n_branches);
fail:
    Py_DECREF(entries);
    return NULL;
}

/* ik.ScalarSolver.solutions_reference: the IKSolution of every sorted entry, q the rows of
 * one read-only (n, 6) array (from rows(bytes of the q values)), within_limits
 * not out_of_limits, branch its name; the entries' float objects are reused. */
static PyObject *Kernel_solutions(Kernel *k, PyObject *entries)
{
    if (!k->solution_type) {
        PyErr_SetString(PyExc_RuntimeError, "Kernel: not initialised");
        return NULL;
    }
    if (!PyList_Check(entries)) {
        PyErr_SetString(PyExc_TypeError, "solutions(entries): expected a list of entries");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(entries);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *e = PyList_GET_ITEM(entries, i);
        if (!PyTuple_Check(e) || PyTuple_GET_SIZE(e) != 6 || !PyTuple_Check(PyTuple_GET_ITEM(e, 3))
            || PyTuple_GET_SIZE(PyTuple_GET_ITEM(e, 3)) != 6) {
            PyErr_Format(PyExc_TypeError, "solutions: entry %zd is not an entry of entries()", i);
            return NULL;
        }
    }
    PyObject *buffer = PyBytes_FromStringAndSize(NULL, n * 6 * (Py_ssize_t)sizeof(double));
    if (!buffer)
        return NULL;
    double *q = (double *)PyBytes_AS_STRING(buffer);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *qt = PyTuple_GET_ITEM(PyList_GET_ITEM(entries, i), 3);
        for (int j = 0; j < 6; j++) {
            q[6 * i + j] = PyFloat_AsDouble(PyTuple_GET_ITEM(qt, j));
            if (q[6 * i + j] == -1.0 && PyErr_Occurred()) {
                Py_DECREF(buffer);
                return NULL;
            }
        }
    }
    PyObject *Q = PyObject_CallOneArg(k->rows, buffer);
    Py_DECREF(buffer);
    if (!Q)
        return NULL;
    PyObject *result = PyTuple_New(n);
    if (!result) {
        Py_DECREF(Q);
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *e = PyList_GET_ITEM(entries, i);
        long b = PyLong_AsLong(PyTuple_GET_ITEM(e, 2));
        int out_of_limits = PyObject_IsTrue(PyTuple_GET_ITEM(e, 0));
        if ((b == -1 && PyErr_Occurred()) || out_of_limits < 0)
            goto fail;
        if (b < 0 || b >= 8) {
            PyErr_Format(PyExc_ValueError, "solutions: entry %zd has branch %ld", i, b);
            goto fail;
        }
        PyObject *solution = k->solution_type->tp_alloc(k->solution_type, 0);
        if (!solution)
            goto fail;
        PyTuple_SET_ITEM(result, i, solution);
        PyObject *row = PySequence_GetItem(Q, i);
        if (!row)
            goto fail;
        PyObject *values[6] = {row, out_of_limits ? Py_False : Py_True,
                               PyTuple_GET_ITEM(k->branches, b), PyTuple_GET_ITEM(e, 1),
                               PyTuple_GET_ITEM(e, 4), PyTuple_GET_ITEM(e, 5)};
        for (int j = 0; j < 6; j++) {
            if (Py_TYPE(k->slots[j])->tp_descr_set(k->slots[j], solution, values[j]) < 0) {
                Py_DECREF(row);
                goto fail;
            }
        }
        Py_DECREF(row);
    }
    Py_DECREF(Q);
    return result;
fail:
    Py_DECREF(Q);
    Py_DECREF(result);
    return NULL;
}

static void Kernel_dealloc(Kernel *self)
{
    Py_XDECREF(self->solution_type);
    for (int j = 0; j < 6; j++)
        Py_XDECREF(self->slots[j]);
    Py_XDECREF(self->branches);
    Py_XDECREF(self->rows);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyMethodDef Kernel_methods[] = {
    {"entries", (PyCFunction)(void (*)(void))Kernel_entries, METH_FASTCALL,
     "entries(X_BF, target, tool, seed, include_out_of_limits) -> (entries, "
     "out_of_reach_by, singularities, n_branches), as ScalarSolver.entries_reference."},
    {"solutions", (PyCFunction)Kernel_solutions, METH_O,
     "solutions(sorted entries) -> tuple of IKSolution, as "
     "ScalarSolver.solutions_reference."},
    {NULL, NULL, 0, NULL}
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "kr6_kinematics._ik_kernel.Kernel",
    .tp_doc = "The KR 6-2 single-pose IK branch enumeration (constants from ScalarSolver).",
    .tp_basicsize = sizeof(Kernel),
    .tp_itemsize = 0,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Kernel_init,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_methods = Kernel_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_ik_kernel",
    "The single-pose IK branch enumeration of kr6_kinematics.ik in C (bit-identical).",
    -1, NULL, NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit__ik_kernel(void)
{
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    s_shoulder = PyUnicode_InternFromString("shoulder");
    s_elbow = PyUnicode_InternFromString("elbow");
    s_wrist = PyUnicode_InternFromString("wrist");
    if (!s_shoulder || !s_elbow || !s_wrist)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m)
        return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
