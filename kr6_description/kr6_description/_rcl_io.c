/* kr6's calls of rcl in C, on the entities of rclpy nodes (given by their addresses,
 * ``handle.pointer``; the caller keeps each handle alive, ``with handle:``, while a call
 * uses it): robot_state_publisher's /joint_states -> /tf relay, take_all and paced_run.
 *
 * take_all(subscription, limit) -> list of bytes: every message waiting in a
 * subscription (at most limit), as CDR bytes, oldest first (rcl_take_serialized_message;
 * each take returns at once, so the GIL stays held). The node threads that poll
 * their topics at each wake-up (sim_robot's commands, motion_server's joint states) spent
 * a quarter of sim_robot's idle physics thread in rclpy's take of two empty topics
 * (py-spy, ./kr6 bench motion).
 *
 * Relay(subscription, publisher, interval_ns, ignore_timestamp): subscription and
 * publisher are the addresses of rclpy's rcl_subscription_t and rcl_publisher_t
 * (``handle.pointer``); the caller keeps both handles alive (``with handle:``) while it
 * drains.
 *
 * set_order(n_names, key, mask, pick, coeffs, template, stamp_offsets, value_offsets):
 * the JointState name order that robot_state_publisher's core published last
 * (RobotStateCore.native_order): key the CDR bytes of its name sequence of n_names
 * names, compared where mask is 0xff (not the padding: robot_state.name_block_mask),
 * pick the index in the message of each movable joint it names (URDF order), coeffs (n, 7, 4) float64 with a transform's 7 doubles
 * [p; quat_xyzw] = C0 + C1 q + C2 sin(q/2) + C3 cos(q/2), the CDR TFMessage template
 * and the byte offsets of each transform's stamp and doubles.
 *
 * run(wait_set, guard, last_ns, min_period_ns, timeout_ns) -> (status, published,
 * last_ns, pending): the subscription thread's loop in C. Waits (rcl_wait on rclpy's
 * wait set of one subscription and one guard condition, both given by address) for
 * joint states or the guard; then takes them as serialized bytes
 * (rcl_take_serialized_message) until none is waiting: each one of the order above
 * whose stamp is due (at least interval_ns past last_ns, or any stamp with
 * ignore_timestamp), little endian, with as many positions as names and finite
 * positions of the movable joints, is turned into its /tf and published
 * (rcl_publish_serialized_message); then waits out min_period_ns from the wake-up (on
 * the guard alone) before waiting again. It returns only for Python: RUN_PENDING (the
 * first message that needs anything else -- another name order, a throttled, unstamped
 * or backwards stamp, non-finite positions, big endian, malformed -- in pending, for
 * RobotStateCore.tf_from_joint_state to decide), RUN_GUARD (the thread is asked to
 * stop), RUN_NO_READER (joint states are waiting but /tf has no reader: the node counts
 * them, not computed) or RUN_TIMEOUT (timeout_ns without either: the thread checks its
 * context). published: how many it published, the last stamped last_ns. last_ns None:
 * the core has no such order (none published yet, or time went backwards): the next
 * message goes to Python. The GIL is released while it runs.
 *
 * The arithmetic is RobotStateCore's, operation for operation (compiled without FMA
 * contraction), so both give the same bytes (kr6_description/test/test_tf_relay.py).
 *
 * Why: at 250 Hz robot_state_publisher's Python take, compute and publish cost 6-10 % of
 * a core (cold caches at every wake-up), and the fast sim's 14,000 messages a second
 * saturated it: a third of /tf missing (bench/bench_tf.py, bench/bench_motion.py).
 *
 * paced_run(wait_set, subscriptions, publisher, buffer, tick, wall0, step0, step_wall, k,
 * per_wake) -> (status, k): a paced loop in C (sim_robot's realtime physics thread).
 * Wake-up n is due at wall0 + (k + n per_wake - step0) step_wall (CLOCK_MONOTONIC s, as
 * Python's time.monotonic); until then it waits (rcl_wait on rclpy's wait set of the
 * subscriptions, addresses; the GIL released); at the due time it calls tick(lag), lag
 * the seconds it is late, with the GIL: tick returns True once it has written the
 * message to send into buffer (a bytearray only this thread writes), which goes out
 * (rcl_publish_serialized_message) while k advances by per_wake; False to end the loop
 * before that wake-up (RUN_TICK). A message waiting in a subscription ends it before the
 * wake-up too (RUN_DATA: for Python to take). Returns the status and the k reached; an
 * exception of tick is raised, an rcl error RuntimeError.
 *
 * Why: sim_robot's Python wake-up at 250 Hz (sleep, two takes of its command topics,
 * the publish through rclpy) was most of its CPU (bench/bench_motion.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include <time.h>

#include <rcl/error_handling.h>
#include <rcl/publisher.h>
#include <rcl/subscription.h>
#include <rcl/wait.h>
#include <rcutils/allocator.h>
#include <rmw/serialized_message.h>

#define BODY 4
#define TAKE_CAPACITY 1024

enum { RUN_PENDING = 0, RUN_GUARD = 1, RUN_NO_READER = 2, RUN_TIMEOUT = 3, RUN_DATA = 4,
       RUN_TICK = 5 };

typedef struct {
    PyObject_HEAD
    const rcl_subscription_t *subscription;
    const rcl_publisher_t *publisher;
    long long interval_ns;
    int ignore_timestamp;
    rmw_serialized_message_t taken;
    int have_taken;
    /* the name order */
    int have_order;
    unsigned char *key, *mask;
    Py_ssize_t key_len;
    Py_ssize_t n_names, n;
    long long *pick;
    double *coeffs;                 /* (n, 7, 4) */
    unsigned char *template;
    Py_ssize_t template_len;
    long long *stamp_offsets, *value_offsets;
} Relay;

static void clear_order(Relay *self)
{
    PyMem_RawFree(self->key);
    PyMem_RawFree(self->mask);
    PyMem_RawFree(self->pick);
    PyMem_RawFree(self->coeffs);
    PyMem_RawFree(self->template);
    PyMem_RawFree(self->stamp_offsets);
    PyMem_RawFree(self->value_offsets);
    self->key = self->mask = self->template = NULL;
    self->pick = self->stamp_offsets = self->value_offsets = NULL;
    self->coeffs = NULL;
    self->have_order = 0;
}

static void relay_dealloc(Relay *self)
{
    clear_order(self);
    if (self->have_taken && rmw_serialized_message_fini(&self->taken) != RMW_RET_OK)
        rcutils_reset_error();
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int relay_init(Relay *self, PyObject *args, PyObject *kwds)
{
    static char *keywords[] = {"subscription", "publisher", "interval_ns",
                               "ignore_timestamp", NULL};
    unsigned long long subscription, publisher;
    long long interval_ns;
    int ignore_timestamp;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "KKLp", keywords, &subscription,
                                     &publisher, &interval_ns, &ignore_timestamp))
        return -1;
    if (!subscription || !publisher) {
        PyErr_SetString(PyExc_ValueError, "subscription and publisher must not be null");
        return -1;
    }
    if (interval_ns < 0) {
        PyErr_SetString(PyExc_ValueError, "interval_ns must not be negative");
        return -1;
    }
    self->subscription = (const rcl_subscription_t *)(uintptr_t)subscription;
    self->publisher = (const rcl_publisher_t *)(uintptr_t)publisher;
    self->interval_ns = interval_ns;
    self->ignore_timestamp = ignore_timestamp;
    if (!self->have_taken) {
        rcutils_allocator_t allocator = rcutils_get_default_allocator();
        self->taken = rmw_get_zero_initialized_serialized_message();
        if (rmw_serialized_message_init(&self->taken, TAKE_CAPACITY, &allocator) != RMW_RET_OK) {
            rcutils_reset_error();
            PyErr_NoMemory();
            return -1;
        }
        self->have_taken = 1;
    }
    return 0;
}

/* A contiguous buffer of `n` items of `itemsize` bytes (n < 0: any count), copied. */
static void *copy_buffer(PyObject *obj, Py_ssize_t itemsize, Py_ssize_t n,
                         Py_ssize_t *count, const char *what)
{
    Py_buffer view;
    void *copy;
    if (PyObject_GetBuffer(obj, &view, PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (view.len % itemsize || (n >= 0 && view.len != n * itemsize)) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, not %zd items of %zd", what,
                     view.len, n, itemsize);
        PyBuffer_Release(&view);
        return NULL;
    }
    copy = PyMem_RawMalloc(view.len ? view.len : 1);
    if (!copy) {
        PyBuffer_Release(&view);
        PyErr_NoMemory();
        return NULL;
    }
    memcpy(copy, view.buf, view.len);
    if (count)
        *count = view.len / itemsize;
    PyBuffer_Release(&view);
    return copy;
}

static PyObject *relay_set_order(Relay *self, PyObject *args)
{
    PyObject *key, *mask, *pick, *coeffs, *template, *stamps, *values;
    Py_ssize_t n, k, n_names;
    if (!PyArg_ParseTuple(args, "nOOOOOOO", &n_names, &key, &mask, &pick, &coeffs,
                          &template, &stamps, &values))
        return NULL;
    clear_order(self);
    if (!(self->key = copy_buffer(key, 1, -1, &self->key_len, "key"))
        || !(self->mask = copy_buffer(mask, 1, self->key_len, NULL, "mask"))
        || !(self->pick = copy_buffer(pick, 8, -1, &n, "pick"))
        || !(self->coeffs = copy_buffer(coeffs, 8, n * 28, NULL, "coeffs"))
        || !(self->template = copy_buffer(template, 1, -1, &self->template_len, "template"))
        || !(self->stamp_offsets = copy_buffer(stamps, 8, n, NULL, "stamp_offsets"))
        || !(self->value_offsets = copy_buffer(values, 8, n, NULL, "value_offsets"))) {
        clear_order(self);
        return NULL;
    }
    for (k = 0; k < n; k++) {
        if (self->pick[k] < 0 || self->pick[k] >= n_names
            || self->stamp_offsets[k] < BODY || self->stamp_offsets[k] + 8 > self->template_len
            || self->value_offsets[k] < BODY
            || self->value_offsets[k] + 56 > self->template_len) {
            clear_order(self);
            PyErr_SetString(PyExc_ValueError, "pick or offsets out of range");
            return NULL;
        }
    }
    self->n = n;
    self->n_names = n_names;
    self->have_order = 1;
    Py_RETURN_NONE;
}

static inline uint32_t u32_at(const unsigned char *data, Py_ssize_t offset)
{
    uint32_t value;
    memcpy(&value, data + offset, 4);
    return value;
}

/* 1 when this message is one of the order, due and fit for the fast path; its stamp in
 * *stamp_ns and the offset of its positions in *positions. */
static int fits(const Relay *self, const unsigned char *data, Py_ssize_t len,
                long long last_ns, int have_last, long long *stamp_ns,
                Py_ssize_t *positions)
{
    Py_ssize_t start, end, offset, k;
    uint32_t frame_id_len, count;
    int32_t sec;
    uint32_t nanosec;
    long long stamp;
    if (len < BODY + 12 || data[0] != 0 || data[1] != 1)
        return 0;
    frame_id_len = u32_at(data, BODY + 8);
    if (frame_id_len > (uint32_t)len)
        return 0;
    start = BODY + (12 + (Py_ssize_t)frame_id_len + 3) / 4 * 4;
    end = start + self->key_len;
    if (end + 4 > len)
        return 0;
    for (k = 0; k < self->key_len; k++)
        if ((data[start + k] ^ self->key[k]) & self->mask[k])
            return 0;
    count = u32_at(data, end);
    if ((Py_ssize_t)count != self->n_names)
        return 0;
    offset = end + 4;
    if (count)
        offset = BODY + (offset - BODY + 7) / 8 * 8;
    if (offset + 8 * (Py_ssize_t)count > len)
        return 0;
    memcpy(&sec, data + BODY, 4);
    memcpy(&nanosec, data + BODY + 4, 4);
    stamp = (long long)sec * 1000000000LL + (long long)nanosec;
    if (!have_last || (!self->ignore_timestamp && stamp < last_ns + self->interval_ns))
        return 0;
    for (k = 0; k < self->n; k++) {
        double q;
        memcpy(&q, data + offset + 8 * self->pick[k], 8);
        if (!isfinite(q))
            return 0;
    }
    *stamp_ns = stamp;
    *positions = offset;
    return 1;
}

/* The order's TFMessage for this message, in self->template. */
static void fill(Relay *self, const unsigned char *data, Py_ssize_t positions)
{
    Py_ssize_t k;
    int i;
    for (k = 0; k < self->n; k++) {
        double q, h, s, c, out[7];
        const double *C = self->coeffs + 28 * k;
        memcpy(&q, data + positions + 8 * self->pick[k], 8);
        h = 0.5 * q;
        s = sin(h);
        c = cos(h);
        for (i = 0; i < 7; i++)
            out[i] = C[4 * i] + C[4 * i + 1] * q + C[4 * i + 2] * s + C[4 * i + 3] * c;
        memcpy(self->template + self->stamp_offsets[k], data + BODY, 8);
        memcpy(self->template + self->value_offsets[k], out, sizeof out);
    }
}

/* What run did (no Python objects: filled with the GIL released). */
typedef struct {
    long long last_ns;
    int have_last, pending, status;
    Py_ssize_t published;
    rcl_ret_t ret;
    const char *failure;            /* the rcl call that failed, or NULL */
} Outcome;

/* Record a failed rcl call in out; -1. */
static int failed(Outcome *out, rcl_ret_t ret, const char *call)
{
    out->ret = ret;
    out->failure = call;
    return -1;
}

/* Take and publish until no joint state is waiting (0) or one is pending (1); -1 with
 * out->failure on an rcl error. */
static int drain_waiting(Relay *self, Outcome *out)
{
    long long stamp_ns = 0;
    Py_ssize_t positions;
    for (;;) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        rcl_ret_t ret = rcl_take_serialized_message(self->subscription, &self->taken, &info,
                                                    NULL);
        if (ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED)
            return 0;
        if (ret != RCL_RET_OK)
            return failed(out, ret, "rcl_take_serialized_message");
        if (!self->have_order
            || !fits(self, self->taken.buffer, (Py_ssize_t)self->taken.buffer_length,
                     out->last_ns, out->have_last, &stamp_ns, &positions)) {
            out->pending = 1;
            return 1;
        }
        fill(self, self->taken.buffer, positions);
        {
            rmw_serialized_message_t msg = rmw_get_zero_initialized_serialized_message();
            msg.buffer = self->template;
            msg.buffer_length = (size_t)self->template_len;
            msg.buffer_capacity = (size_t)self->template_len;
            msg.allocator = rcutils_get_default_allocator();
            ret = rcl_publish_serialized_message(self->publisher, &msg, NULL);
        }
        if (ret != RCL_RET_OK)
            return failed(out, ret, "rcl_publish_serialized_message");
        out->published++;
        out->last_ns = stamp_ns;
        out->have_last = 1;
    }
}

static int parse_last(PyObject *arg, Outcome *out)
{
    memset(out, 0, sizeof *out);
    out->have_last = arg != Py_None;
    if (out->have_last) {
        out->last_ns = PyLong_AsLongLong(arg);
        if (out->last_ns == -1 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

/* (status, published, last_ns, pending) of run. */
static PyObject *outcome(Relay *self, const Outcome *out)
{
    PyObject *pending, *last;
    if (out->failure) {
        PyErr_Format(PyExc_RuntimeError, "%s failed (%d): %s (%zd published before)",
                     out->failure, (int)out->ret, rcl_get_error_string().str,
                     out->published);
        rcl_reset_error();
        return NULL;
    }
    if (out->pending)
        pending = PyBytes_FromStringAndSize((const char *)self->taken.buffer,
                                            (Py_ssize_t)self->taken.buffer_length);
    else
        pending = Py_NewRef(Py_None);
    if (!pending)
        return NULL;
    last = out->have_last ? PyLong_FromLongLong(out->last_ns) : Py_NewRef(Py_None);
    if (!last) {
        Py_DECREF(pending);
        return NULL;
    }
    return Py_BuildValue("inNN", out->status, out->published, last, pending);
}

static long long monotonic_ns(void)
{
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (long long)now.tv_sec * 1000000000LL + now.tv_nsec;
}

/* One rcl_wait on the subscription (if with_subscription) and the guard: 1 when the
 * guard was triggered, 0 otherwise (*ready: the subscription has data); -1 on error. */
static int wait_once(Relay *self, rcl_wait_set_t *wait_set,
                     const rcl_guard_condition_t *guard, int with_subscription,
                     long long timeout_ns, int *ready, Outcome *out)
{
    rcl_ret_t ret = rcl_wait_set_clear(wait_set);
    if (ret == RCL_RET_OK && with_subscription)
        ret = rcl_wait_set_add_subscription(wait_set, self->subscription, NULL);
    if (ret == RCL_RET_OK)
        ret = rcl_wait_set_add_guard_condition(wait_set, guard, NULL);
    if (ret != RCL_RET_OK)
        return failed(out, ret, "rcl_wait_set_add");
    ret = rcl_wait(wait_set, timeout_ns);
    *ready = 0;
    if (ret == RCL_RET_TIMEOUT)
        return 0;
    if (ret != RCL_RET_OK)
        return failed(out, ret, "rcl_wait");
    if (wait_set->size_of_guard_conditions > 0 && wait_set->guard_conditions[0])
        return 1;
    *ready = with_subscription && wait_set->size_of_subscriptions > 0
        && wait_set->subscriptions[0] != NULL;
    return 0;
}

static PyObject *relay_run(Relay *self, PyObject *args)
{
    unsigned long long wait_set_address, guard_address;
    PyObject *last;
    long long min_period_ns, timeout_ns;
    Outcome out;
    rcl_wait_set_t *wait_set;
    const rcl_guard_condition_t *guard;
    if (!PyArg_ParseTuple(args, "KKOLL", &wait_set_address, &guard_address, &last,
                          &min_period_ns, &timeout_ns))
        return NULL;
    if (!wait_set_address || !guard_address) {
        PyErr_SetString(PyExc_ValueError, "wait_set and guard must not be null");
        return NULL;
    }
    if (parse_last(last, &out) < 0)
        return NULL;
    wait_set = (rcl_wait_set_t *)(uintptr_t)wait_set_address;
    guard = (const rcl_guard_condition_t *)(uintptr_t)guard_address;
    Py_BEGIN_ALLOW_THREADS
    for (;;) {
        int ready, woken_by_guard;
        long long woken, remaining;
        size_t readers = 0;
        woken_by_guard = wait_once(self, wait_set, guard, 1, timeout_ns, &ready, &out);
        if (woken_by_guard < 0)
            break;
        if (woken_by_guard) {
            out.status = RUN_GUARD;
            break;
        }
        if (!ready) {
            out.status = RUN_TIMEOUT;
            break;
        }
        woken = monotonic_ns();
        if (rcl_publisher_get_subscription_count(self->publisher, &readers) != RCL_RET_OK) {
            failed(&out, RCL_RET_ERROR, "rcl_publisher_get_subscription_count");
            break;
        }
        if (readers == 0) {
            out.status = RUN_NO_READER;
            break;
        }
        if (drain_waiting(self, &out) != 0) {
            out.status = RUN_PENDING;
            break;
        }
        remaining = min_period_ns - (monotonic_ns() - woken);
        if (remaining > 0) {
            woken_by_guard = wait_once(self, wait_set, guard, 0, remaining, &ready, &out);
            if (woken_by_guard < 0)
                break;
            if (woken_by_guard) {
                out.status = RUN_GUARD;
                break;
            }
        }
    }
    Py_END_ALLOW_THREADS
    return outcome(self, &out);
}

static PyObject *take_all(PyObject *module, PyObject *args)
{
    unsigned long long address;
    Py_ssize_t limit;
    PyObject *taken;
    const rcl_subscription_t *subscription;
    rcutils_allocator_t allocator = rcutils_get_default_allocator();
    rmw_serialized_message_t msg = rmw_get_zero_initialized_serialized_message();
    (void)module;
    if (!PyArg_ParseTuple(args, "Kn", &address, &limit))
        return NULL;
    if (!address) {
        PyErr_SetString(PyExc_ValueError, "subscription must not be null");
        return NULL;
    }
    subscription = (const rcl_subscription_t *)(uintptr_t)address;
    if (!(taken = PyList_New(0)))
        return NULL;
    if (rmw_serialized_message_init(&msg, TAKE_CAPACITY, &allocator) != RMW_RET_OK) {
        rcutils_reset_error();
        Py_DECREF(taken);
        return PyErr_NoMemory();
    }
    while (PyList_GET_SIZE(taken) < limit) {
        rmw_message_info_t info = rmw_get_zero_initialized_message_info();
        rcl_ret_t ret = rcl_take_serialized_message(subscription, &msg, &info, NULL);
        PyObject *data;
        if (ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED)
            break;
        if (ret != RCL_RET_OK) {
            PyErr_Format(PyExc_RuntimeError, "rcl_take_serialized_message failed (%d): %s",
                         (int)ret, rcl_get_error_string().str);
            rcl_reset_error();
            Py_CLEAR(taken);
            break;
        }
        data = PyBytes_FromStringAndSize((const char *)msg.buffer,
                                         (Py_ssize_t)msg.buffer_length);
        if (!data || PyList_Append(taken, data) < 0) {
            Py_XDECREF(data);
            Py_CLEAR(taken);
            break;
        }
        Py_DECREF(data);
    }
    if (rmw_serialized_message_fini(&msg) != RMW_RET_OK)
        rcutils_reset_error();
    return taken;
}

#define PACED_MAX_SUBSCRIPTIONS 8

/* paced_run: see the module comment. */
static PyObject *paced_run(PyObject *module, PyObject *args)
{
    unsigned long long wait_set_address, publisher_address;
    PyObject *subscriptions, *buffer, *tick, *fast = NULL;
    double wall0, step_wall;
    long long step0, k, per_wake;
    const rcl_subscription_t *subs[PACED_MAX_SUBSCRIPTIONS];
    Py_ssize_t n_subs;
    rcl_wait_set_t *wait_set;
    const rcl_publisher_t *publisher;
    int status = -1;
    const char *failure = NULL;
    rcl_ret_t ret = RCL_RET_OK;
    (void)module;
    if (!PyArg_ParseTuple(args, "KOKOOdLdLL", &wait_set_address, &subscriptions,
                          &publisher_address, &buffer, &tick, &wall0, &step0, &step_wall, &k,
                          &per_wake))
        return NULL;
    if (!wait_set_address || !publisher_address || !PyByteArray_Check(buffer)
        || !PyCallable_Check(tick) || per_wake < 1 || !(step_wall > 0.0)) {
        PyErr_SetString(PyExc_ValueError, "paced_run: null wait set or publisher, buffer not a "
                        "bytearray, tick not callable, per_wake < 1 or step_wall <= 0");
        return NULL;
    }
    if (!(fast = PySequence_Fast(subscriptions, "subscriptions")))
        return NULL;
    n_subs = PySequence_Fast_GET_SIZE(fast);
    if (n_subs < 1 || n_subs > PACED_MAX_SUBSCRIPTIONS) {
        Py_DECREF(fast);
        PyErr_SetString(PyExc_ValueError, "paced_run: 1 to 8 subscriptions (rcl_wait needs "
                        "an entity)");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < n_subs; ++i) {
        unsigned long long address = PyLong_AsUnsignedLongLong(PySequence_Fast_GET_ITEM(fast, i));
        if (PyErr_Occurred() || !address) {
            Py_DECREF(fast);
            if (!PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "paced_run: null subscription");
            return NULL;
        }
        subs[i] = (const rcl_subscription_t *)(uintptr_t)address;
    }
    Py_DECREF(fast);
    wait_set = (rcl_wait_set_t *)(uintptr_t)wait_set_address;
    publisher = (const rcl_publisher_t *)(uintptr_t)publisher_address;
    Py_BEGIN_ALLOW_THREADS
    for (;;) {
        double due = wall0 + (double)(k + per_wake - step0) * step_wall;
        long long now_ns = monotonic_ns();
        double lag = (double)now_ns / 1e9 - due;
        PyObject *result;
        int go;
        if (lag < 0.0) {
            long long timeout_ns = (long long)(-lag * 1e9) + 1;
            ret = rcl_wait_set_clear(wait_set);
            for (Py_ssize_t i = 0; ret == RCL_RET_OK && i < n_subs; ++i)
                ret = rcl_wait_set_add_subscription(wait_set, subs[i], NULL);
            if (ret != RCL_RET_OK) {
                failure = "rcl_wait_set_add_subscription";
                break;
            }
            ret = rcl_wait(wait_set, timeout_ns);
            if (ret == RCL_RET_TIMEOUT)
                continue;               /* due now (or woken early: wait again) */
            if (ret != RCL_RET_OK) {
                failure = "rcl_wait";
                break;
            }
            for (size_t i = 0; i < wait_set->size_of_subscriptions; ++i)
                if (wait_set->subscriptions[i])
                    status = RUN_DATA;
            if (status == RUN_DATA)
                break;
            continue;
        }
        Py_BLOCK_THREADS
        result = PyObject_CallFunction(tick, "d", lag);
        go = result ? PyObject_IsTrue(result) : -1;
        Py_XDECREF(result);
        if (go < 0) {
            Py_UNBLOCK_THREADS
            break;                      /* the tick's exception */
        }
        if (!go) {
            Py_UNBLOCK_THREADS
            status = RUN_TICK;
            break;
        }
        {
            rmw_serialized_message_t msg = rmw_get_zero_initialized_serialized_message();
            msg.buffer = (uint8_t *)PyByteArray_AS_STRING(buffer);
            msg.buffer_length = msg.buffer_capacity = (size_t)PyByteArray_GET_SIZE(buffer);
            msg.allocator = rcutils_get_default_allocator();
            Py_UNBLOCK_THREADS          /* only this thread writes the buffer */
            k += per_wake;
            ret = rcl_publish_serialized_message(publisher, &msg, NULL);
        }
        if (ret != RCL_RET_OK) {
            failure = "rcl_publish_serialized_message";
            break;
        }
    }
    Py_END_ALLOW_THREADS
    if (failure) {
        PyErr_Format(PyExc_RuntimeError, "paced_run: %s failed (%d): %s", failure, (int)ret,
                     rcl_get_error_string().str);
        rcl_reset_error();
        return NULL;
    }
    if (status < 0)
        return NULL;
    return Py_BuildValue("(iL)", status, k);
}

static PyMethodDef module_methods[] = {
    {"take_all", take_all, METH_VARARGS,
     "take_all(subscription, limit) -> every waiting message as CDR bytes, oldest first"},
    {"paced_run", paced_run, METH_VARARGS,
     "paced_run(wait_set, subscriptions, publisher, buffer, tick, wall0, step0, step_wall, k, "
     "per_wake) -> (status, k)"},
    {NULL, NULL, 0, NULL},
};

static PyMethodDef relay_methods[] = {
    {"set_order", (PyCFunction)relay_set_order, METH_VARARGS,
     "set_order(n_names, key, mask, pick, coeffs, template, stamp_offsets, value_offsets)"},
    {"run", (PyCFunction)relay_run, METH_VARARGS,
     "run(wait_set, guard, last_ns, min_period_ns, timeout_ns) -> "
     "(status, published, last_ns, pending bytes or None)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject RelayType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "kr6_description._rcl_io.Relay",
    .tp_basicsize = sizeof(Relay),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "/joint_states -> /tf relay on rcl (see the module's source)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)relay_init,
    .tp_dealloc = (destructor)relay_dealloc,
    .tp_methods = relay_methods,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rcl_io",
    "kr6's calls of rcl in C: robot_state_publisher's relay, take_all", -1, module_methods,
};

PyMODINIT_FUNC PyInit__rcl_io(void)
{
    PyObject *m;
    if (PyType_Ready(&RelayType) < 0)
        return NULL;
    m = PyModule_Create(&module);
    if (!m)
        return NULL;
    if (PyModule_AddObjectRef(m, "Relay", (PyObject *)&RelayType) < 0
        || PyModule_AddIntConstant(m, "RUN_PENDING", RUN_PENDING) < 0
        || PyModule_AddIntConstant(m, "RUN_GUARD", RUN_GUARD) < 0
        || PyModule_AddIntConstant(m, "RUN_NO_READER", RUN_NO_READER) < 0
        || PyModule_AddIntConstant(m, "RUN_TIMEOUT", RUN_TIMEOUT) < 0
        || PyModule_AddIntConstant(m, "RUN_DATA", RUN_DATA) < 0
        || PyModule_AddIntConstant(m, "RUN_TICK", RUN_TICK) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
