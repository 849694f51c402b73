/* MoveIt's /compute_fk and /compute_ik requests taken and answered in C, on rcl, for
 * kinematics_server's services (rclpy's rcl_service_t given by address,
 * ``handle.pointer``; the caller keeps the handle alive, ``with handle:``, during a call).
 *
 * serve_fk(service, callback) -> bool and serve_ik(service, callback) -> bool: take one
 * request (rcl_take_request into moveit_msgs' C struct; False when none is waiting),
 * read the fields that the answer depends on into plain Python values, call
 * callback(*fields), write the answer it returns into moveit_msgs' C response and send
 * it (rcl_send_response); True.
 *
 * FK fields: (header.frame_id, fk_link_names, robot_state.multi_dof_joint_state.joint_names,
 * robot_state.joint_state.name, robot_state.joint_state.position): moveit_kinematics.FKQuery.
 * IK fields: (group_name, avoid_collisions, len(robot_state.attached_collision_objects),
 * multi-DOF joint names, joint_state.name, joint_state.position, ik_link_name,
 * pose_stamped as (frame_id, x, y, z, qx, qy, qz, qw), pose_stamped_vector as a list of
 * those, ik_link_names, the numbers of position, orientation and visibility
 * constraints, joint_constraints as (joint_name, position, tolerance_above,
 * tolerance_below), timeout.sec, timeout.nanosec): moveit_kinematics.IKQuery.
 * Strings are decoded from UTF-8 with "replace", as rclpy does.
 *
 * The answer is an object with attributes val, message, source, frame_id and, for FK,
 * stamp_sec, stamp_nanosec, links (list of str) and poses (list of (x, y, z, qx, qy, qz,
 * qw)), for IK joint_names (names) and q (floats, or None: solution left empty):
 * moveit_kinematics.FKAnswer and IKAnswer, whose fill_* functions write the same into
 * rclpy messages (the two give the same bytes: test_moveit_io.py). A callback that raises
 * or returns anything else gets the default response sent (a request is always
 * answered), then its error is raised.
 *
 * Why: rclpy's conversion of these nested messages to Python and back is most of a
 * round trip (a GetPositionIK request 0.13 ms to Python, its response 0.02 ms back, the
 * kinematics 0.05 ms), and it made /compute_ik's p50 1.1-1.4x that of a server of the
 * same type answering a canned response (bench/bench_moveit.py).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#include <geometry_msgs/msg/detail/pose_stamped__functions.h>
#include <moveit_msgs/srv/detail/get_position_fk__functions.h>
#include <moveit_msgs/srv/detail/get_position_fk__struct.h>
#include <moveit_msgs/srv/detail/get_position_ik__functions.h>
#include <moveit_msgs/srv/detail/get_position_ik__struct.h>
#include <rcl/error_handling.h>
#include <rcl/service.h>
#include <rosidl_runtime_c/primitives_sequence_functions.h>
#include <rosidl_runtime_c/string_functions.h>

/* -- C -> Python ------------------------------------------------------------------------ */

static PyObject *str_of(const rosidl_runtime_c__String *s)
{
    return PyUnicode_DecodeUTF8(s->data ? s->data : "", (Py_ssize_t)s->size, "replace");
}

static PyObject *strings_of(const rosidl_runtime_c__String__Sequence *seq)
{
    PyObject *list = PyList_New((Py_ssize_t)seq->size);
    if (!list)
        return NULL;
    for (size_t i = 0; i < seq->size; ++i) {
        PyObject *s = str_of(&seq->data[i]);
        if (!s) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, s);
    }
    return list;
}

static PyObject *doubles_of(const rosidl_runtime_c__double__Sequence *seq)
{
    PyObject *list = PyList_New((Py_ssize_t)seq->size);
    if (!list)
        return NULL;
    for (size_t i = 0; i < seq->size; ++i) {
        PyObject *x = PyFloat_FromDouble(seq->data[i]);
        if (!x) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, x);
    }
    return list;
}

static PyObject *pose_stamped_of(const geometry_msgs__msg__PoseStamped *p)
{
    const geometry_msgs__msg__Pose *pose = &p->pose;
    return Py_BuildValue("(Nddddddd)", str_of(&p->header.frame_id), pose->position.x,
                         pose->position.y, pose->position.z, pose->orientation.x,
                         pose->orientation.y, pose->orientation.z, pose->orientation.w);
}

static PyObject *fk_fields(const moveit_msgs__srv__GetPositionFK_Request *req)
{
    const moveit_msgs__msg__RobotState *state = &req->robot_state;
    return Py_BuildValue("(NNNNN)", str_of(&req->header.frame_id),
                         strings_of(&req->fk_link_names),
                         strings_of(&state->multi_dof_joint_state.joint_names),
                         strings_of(&state->joint_state.name),
                         doubles_of(&state->joint_state.position));
}

static PyObject *ik_fields(const moveit_msgs__srv__GetPositionIK_Request *req)
{
    const moveit_msgs__msg__PositionIKRequest *ik = &req->ik_request;
    const moveit_msgs__msg__RobotState *state = &ik->robot_state;
    const moveit_msgs__msg__Constraints *c = &ik->constraints;
    PyObject *vector = PyList_New((Py_ssize_t)ik->pose_stamped_vector.size);
    PyObject *joint = PyList_New((Py_ssize_t)c->joint_constraints.size);
    if (!vector || !joint)
        goto fail;
    for (size_t i = 0; i < ik->pose_stamped_vector.size; ++i) {
        PyObject *pose = pose_stamped_of(&ik->pose_stamped_vector.data[i]);
        if (!pose)
            goto fail;
        PyList_SET_ITEM(vector, (Py_ssize_t)i, pose);
    }
    for (size_t i = 0; i < c->joint_constraints.size; ++i) {
        const moveit_msgs__msg__JointConstraint *jc = &c->joint_constraints.data[i];
        PyObject *item = Py_BuildValue("(Nddd)", str_of(&jc->joint_name), jc->position,
                                       jc->tolerance_above, jc->tolerance_below);
        if (!item)
            goto fail;
        PyList_SET_ITEM(joint, (Py_ssize_t)i, item);
    }
    return Py_BuildValue("(NONNNNNNNNnnnNiI)", str_of(&ik->group_name),
                         ik->avoid_collisions ? Py_True : Py_False,
                         PyLong_FromSize_t(state->attached_collision_objects.size),
                         strings_of(&state->multi_dof_joint_state.joint_names),
                         strings_of(&state->joint_state.name),
                         doubles_of(&state->joint_state.position),
                         str_of(&ik->ik_link_name), pose_stamped_of(&ik->pose_stamped),
                         vector, strings_of(&ik->ik_link_names),
                         (Py_ssize_t)c->position_constraints.size,
                         (Py_ssize_t)c->orientation_constraints.size,
                         (Py_ssize_t)c->visibility_constraints.size, joint,
                         (int)ik->timeout.sec, (unsigned int)ik->timeout.nanosec);
fail:
    Py_XDECREF(vector);
    Py_XDECREF(joint);
    return NULL;
}

/* -- Python -> C ------------------------------------------------------------------------ */

static int assign(rosidl_runtime_c__String *dst, PyObject *src)
{
    Py_ssize_t n;
    const char *s;
    if (!PyUnicode_Check(src)) {
        PyErr_Format(PyExc_TypeError, "expected str, got %s", Py_TYPE(src)->tp_name);
        return -1;
    }
    s = PyUnicode_AsUTF8AndSize(src, &n);
    if (!s)
        return -1;
    if (!rosidl_runtime_c__String__assignn(dst, s, (size_t)n)) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* attribute name of obj as a new reference; NULL with an error set */
static PyObject *attr(PyObject *obj, const char *name)
{
    return PyObject_GetAttrString(obj, name);
}

static int assign_attr(rosidl_runtime_c__String *dst, PyObject *obj, const char *name)
{
    PyObject *value = attr(obj, name);
    int ret;
    if (!value)
        return -1;
    ret = assign(dst, value);
    Py_DECREF(value);
    return ret;
}

static int long_attr(PyObject *obj, const char *name, long long *out)
{
    PyObject *value = attr(obj, name);
    if (!value)
        return -1;
    *out = PyLong_AsLongLong(value);
    Py_DECREF(value);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int error_code(moveit_msgs__msg__MoveItErrorCodes *code, PyObject *answer)
{
    long long val;
    if (long_attr(answer, "val", &val) < 0)
        return -1;
    if (val < INT32_MIN || val > INT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "val: not an int32");
        return -1;
    }
    code->val = (int32_t)val;
    if (assign_attr(&code->message, answer, "message") < 0)
        return -1;
    return assign_attr(&code->source, answer, "source");
}

static int doubles(double *out, Py_ssize_t n, PyObject *seq, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    if (!fast)
        return -1;
    if (PySequence_Fast_GET_SIZE(fast) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd values, got %zd", what, n,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        out[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(fast, i));
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static int fill_strings(rosidl_runtime_c__String__Sequence *dst, PyObject *fast)
{
    Py_ssize_t n = PySequence_Fast_GET_SIZE(fast);
    if (!rosidl_runtime_c__String__Sequence__init(dst, (size_t)n)) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i)
        if (assign(&dst->data[i], PySequence_Fast_GET_ITEM(fast, i)) < 0)
            return -1;
    return 0;
}

static int fk_response(moveit_msgs__srv__GetPositionFK_Response *res, PyObject *answer)
{
    long long sec, nanosec;
    PyObject *links = NULL, *poses = NULL, *frame_id = NULL, *seq;
    Py_ssize_t n;
    int ret = -1;
    if (error_code(&res->error_code, answer) < 0 || long_attr(answer, "stamp_sec", &sec) < 0
        || long_attr(answer, "stamp_nanosec", &nanosec) < 0)
        return -1;
    if (sec < INT32_MIN || sec > INT32_MAX || nanosec < 0 || nanosec > UINT32_MAX) {
        PyErr_SetString(PyExc_OverflowError, "stamp: out of builtin_interfaces/Time's range");
        return -1;
    }
    if (!(seq = attr(answer, "links")))
        return -1;
    links = PySequence_Fast(seq, "links");
    Py_DECREF(seq);
    if (!links || !(seq = attr(answer, "poses")))
        goto done;
    poses = PySequence_Fast(seq, "poses");
    Py_DECREF(seq);
    if (!poses || !(frame_id = attr(answer, "frame_id"))
        || fill_strings(&res->fk_link_names, links) < 0)
        goto done;
    n = PySequence_Fast_GET_SIZE(poses);
    if (!geometry_msgs__msg__PoseStamped__Sequence__init(&res->pose_stamped, (size_t)n)) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        geometry_msgs__msg__PoseStamped *p = &res->pose_stamped.data[i];
        double v[7];
        if (doubles(v, 7, PySequence_Fast_GET_ITEM(poses, i), "poses[i]") < 0
            || assign(&p->header.frame_id, frame_id) < 0)
            goto done;
        p->header.stamp.sec = (int32_t)sec;
        p->header.stamp.nanosec = (uint32_t)nanosec;
        p->pose.position.x = v[0];
        p->pose.position.y = v[1];
        p->pose.position.z = v[2];
        p->pose.orientation.x = v[3];
        p->pose.orientation.y = v[4];
        p->pose.orientation.z = v[5];
        p->pose.orientation.w = v[6];
    }
    ret = 0;
done:
    Py_XDECREF(links);
    Py_XDECREF(poses);
    Py_XDECREF(frame_id);
    return ret;
}

static int ik_response(moveit_msgs__srv__GetPositionIK_Response *res, PyObject *answer)
{
    sensor_msgs__msg__JointState *js = &res->solution.joint_state;
    PyObject *q, *seq, *names;
    Py_ssize_t n;
    int ret = -1;
    if (error_code(&res->error_code, answer) < 0 || !(q = attr(answer, "q")))
        return -1;
    if (q == Py_None) {
        Py_DECREF(q);
        return 0;
    }
    if (!(seq = attr(answer, "joint_names"))) {
        Py_DECREF(q);
        return -1;
    }
    names = PySequence_Fast(seq, "joint_names");
    Py_DECREF(seq);
    if (!names)
        goto done;
    n = PySequence_Fast_GET_SIZE(names);
    if (assign_attr(&js->header.frame_id, answer, "frame_id") < 0
        || fill_strings(&js->name, names) < 0)
        goto done;
    if (!rosidl_runtime_c__double__Sequence__init(&js->position, (size_t)n)) {
        PyErr_NoMemory();
        goto done;
    }
    ret = doubles(js->position.data, n, q, "q");
done:
    Py_DECREF(q);
    Py_XDECREF(names);
    return ret;
}

/* -- the services ------------------------------------------------------------------------ */

typedef void *(*create_fn)(void);
typedef void (*destroy_fn)(void *);
typedef PyObject *(*fields_fn)(const void *);
typedef int (*response_fn)(void *, PyObject *);

typedef struct {
    create_fn create_request, create_response;
    destroy_fn destroy_request, destroy_response;
    fields_fn fields;
    response_fn fill;
} Kind;

static PyObject *rcl_failure(const char *what, rcl_ret_t ret)
{
    PyErr_Format(PyExc_RuntimeError, "%s failed (rcl %d): %s", what, (int)ret,
                 rcl_get_error_string().str);
    rcl_reset_error();
    return NULL;
}

static PyObject *serve(const Kind *kind, PyObject *args)
{
    unsigned long long address;
    PyObject *callback, *fields = NULL, *answer = NULL;
    const rcl_service_t *service;
    rmw_request_id_t header;
    void *request, *response = NULL;
    rcl_ret_t ret;
    PyObject *exc_type = NULL, *exc_value = NULL, *exc_tb = NULL;

    if (!PyArg_ParseTuple(args, "KO", &address, &callback))
        return NULL;
    if (!address || !PyCallable_Check(callback)) {
        PyErr_SetString(PyExc_ValueError, "expected a service address and a callable");
        return NULL;
    }
    service = (const rcl_service_t *)(uintptr_t)address;
    if (!(request = kind->create_request()))
        return PyErr_NoMemory();
    ret = rcl_take_request(service, &header, request);
    if (ret == RCL_RET_SERVICE_TAKE_FAILED) {
        kind->destroy_request(request);
        Py_RETURN_FALSE;
    }
    if (ret != RCL_RET_OK) {
        kind->destroy_request(request);
        return rcl_failure("rcl_take_request", ret);
    }
    fields = kind->fields(request);
    kind->destroy_request(request);
    if (fields)
        answer = PyObject_CallObject(callback, fields);
    if (!(response = kind->create_response())) {
        Py_XDECREF(fields);
        Py_XDECREF(answer);
        return PyErr_NoMemory();
    }
    if (answer && kind->fill(response, answer) < 0) {
        /* a half-written answer is not sent: the default response is */
        kind->destroy_response(response);
        response = kind->create_response();
        Py_CLEAR(answer);
    }
    if (!answer)
        PyErr_Fetch(&exc_type, &exc_value, &exc_tb);
    Py_XDECREF(fields);
    Py_XDECREF(answer);
    if (!response) {
        Py_XDECREF(exc_type);
        Py_XDECREF(exc_value);
        Py_XDECREF(exc_tb);
        return PyErr_NoMemory();
    }
    ret = rcl_send_response(service, &header, response);
    kind->destroy_response(response);
    if (exc_type) {
        if (ret != RCL_RET_OK)
            rcl_reset_error();
        PyErr_Restore(exc_type, exc_value, exc_tb);
        return NULL;
    }
    if (ret != RCL_RET_OK)
        return rcl_failure("rcl_send_response", ret);
    Py_RETURN_TRUE;
}

static const Kind FK = {
    (create_fn)moveit_msgs__srv__GetPositionFK_Request__create,
    (create_fn)moveit_msgs__srv__GetPositionFK_Response__create,
    (destroy_fn)moveit_msgs__srv__GetPositionFK_Request__destroy,
    (destroy_fn)moveit_msgs__srv__GetPositionFK_Response__destroy,
    (fields_fn)fk_fields,
    (response_fn)fk_response,
};

static const Kind IK = {
    (create_fn)moveit_msgs__srv__GetPositionIK_Request__create,
    (create_fn)moveit_msgs__srv__GetPositionIK_Response__create,
    (destroy_fn)moveit_msgs__srv__GetPositionIK_Request__destroy,
    (destroy_fn)moveit_msgs__srv__GetPositionIK_Response__destroy,
    (fields_fn)ik_fields,
    (response_fn)ik_response,
};

static PyObject *serve_fk(PyObject *self, PyObject *args)
{
    (void)self;
    return serve(&FK, args);
}

static PyObject *serve_ik(PyObject *self, PyObject *args)
{
    (void)self;
    return serve(&IK, args);
}

static PyMethodDef module_methods[] = {
    {"serve_fk", serve_fk, METH_VARARGS,
     "serve_fk(service, callback) -> bool: take and answer one GetPositionFK request"},
    {"serve_ik", serve_ik, METH_VARARGS,
     "serve_ik(service, callback) -> bool: take and answer one GetPositionIK request"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_moveit_io",
    "MoveIt's GetPositionFK and GetPositionIK requests taken and answered in C, on rcl",
    -1, module_methods,
};

PyMODINIT_FUNC PyInit__moveit_io(void)
{
    return PyModule_Create(&module);
}
