/* The hot loops of `sim.physics` in C: the same Chipmunk calls, in the same order, as the
 * Python code beside them (`PhysicsWorld.step`, `PlanningWorld.step_from`), without a Python
 * call per body and substep. Chipmunk is Pymunk's own copy, reached through the addresses of
 * its functions that `bind` is given (`pymunk._chipmunk_cffi.lib`), so nothing here links
 * against it and the bits are Pymunk's. The GIL stays held: Pymunk's collision handlers are
 * Python callbacks that Chipmunk calls during a step. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

typedef struct { double x, y; } cpVect;

static void *(*space_new)(void);
static void *(*body_new)(double, double);
static void *(*circle_new)(void *, double, cpVect);
static void (*set_iterations)(void *, int);
static void (*set_slop)(void *, double);
static void (*set_position)(void *, cpVect);
static void *(*add_body)(void *, void *);
static void *(*add_shape)(void *, void *);
static void (*set_velocity)(void *, cpVect);
static void (*space_step)(void *, double);
static cpVect (*get_position)(void *);
static cpVect (*get_velocity)(void *);
static void (*remove_shape)(void *, void *);
static void (*remove_body)(void *, void *);
static void (*space_free)(void *);
static void (*shape_free)(void *);
static void (*body_free)(void *);
static int bound = 0;

#define N_AGENTS 4

/* bind(addresses): the 17 function addresses, in the order of `sim.physics._BOUND`. */
static PyObject *bind(PyObject *self, PyObject *args) {
    unsigned long long a[17];
    if (!PyArg_ParseTuple(args, "(KKKKKKKKKKKKKKKKK)", &a[0], &a[1], &a[2], &a[3], &a[4], &a[5],
                          &a[6], &a[7], &a[8], &a[9], &a[10], &a[11], &a[12], &a[13], &a[14],
                          &a[15], &a[16]))
        return NULL;
    space_new = (void *(*)(void))(uintptr_t)a[0];
    body_new = (void *(*)(double, double))(uintptr_t)a[1];
    circle_new = (void *(*)(void *, double, cpVect))(uintptr_t)a[2];
    set_iterations = (void (*)(void *, int))(uintptr_t)a[3];
    set_slop = (void (*)(void *, double))(uintptr_t)a[4];
    set_position = (void (*)(void *, cpVect))(uintptr_t)a[5];
    add_body = (void *(*)(void *, void *))(uintptr_t)a[6];
    add_shape = (void *(*)(void *, void *))(uintptr_t)a[7];
    set_velocity = (void (*)(void *, cpVect))(uintptr_t)a[8];
    space_step = (void (*)(void *, double))(uintptr_t)a[9];
    get_position = (cpVect (*)(void *))(uintptr_t)a[10];
    get_velocity = (cpVect (*)(void *))(uintptr_t)a[11];
    remove_shape = (void (*)(void *, void *))(uintptr_t)a[12];
    remove_body = (void (*)(void *, void *))(uintptr_t)a[13];
    space_free = (void (*)(void *))(uintptr_t)a[14];
    shape_free = (void (*)(void *))(uintptr_t)a[15];
    body_free = (void (*)(void *))(uintptr_t)a[16];
    bound = 1;
    Py_RETURN_NONE;
}

static int check_bound(void) {
    if (!bound) PyErr_SetString(PyExc_RuntimeError, "_chipmunk_loops.bind was not called");
    return bound;
}

/* step_worlds(n, spaces, bodies, targets, substeps, h, out): for each of n worlds, set its 4
 * bodies' velocities to targets (n, 4, 2), take `substeps` steps of h, and write the 4 bodies'
 * positions and body 0's velocity into out (n, 10). Arrays are addresses of contiguous
 * buffers: spaces (n,) and bodies (n, 4) of pointers, targets and out of doubles. */
static PyObject *step_worlds(PyObject *self, PyObject *args) {
    Py_ssize_t n, substeps;
    unsigned long long spaces_at, bodies_at, targets_at, out_at;
    double h;
    if (!PyArg_ParseTuple(args, "nKKKndK", &n, &spaces_at, &bodies_at, &targets_at, &substeps,
                          &h, &out_at))
        return NULL;
    if (!check_bound()) return NULL;
    void *const *spaces = (void *const *)(uintptr_t)spaces_at;
    void *const *bodies = (void *const *)(uintptr_t)bodies_at;
    const double *targets = (const double *)(uintptr_t)targets_at;
    double *out = (double *)(uintptr_t)out_at;
    for (Py_ssize_t i = 0; i < n; i++) {
        void *const *b = bodies + N_AGENTS * i;
        const double *t = targets + 2 * N_AGENTS * i;
        for (int k = 0; k < N_AGENTS; k++) set_velocity(b[k], (cpVect){t[2 * k], t[2 * k + 1]});
        for (Py_ssize_t s = 0; s < substeps; s++) space_step(spaces[i], h);
        double *o = out + (2 * N_AGENTS + 2) * i;
        for (int k = 0; k < N_AGENTS; k++) {
            cpVect p = get_position(b[k]);
            o[2 * k] = p.x;
            o[2 * k + 1] = p.y;
        }
        cpVect v = get_velocity(b[0]);
        o[2 * N_AGENTS] = v.x;
        o[2 * N_AGENTS + 1] = v.y;
    }
    Py_RETURN_NONE;
}

/* plan_steps(n, statics, n_static, positions, targets, iterations, slop, mass, radius,
 * substeps, h, out): n times `PlanningWorld.step_from`: a new space with new bodies at
 * positions (n, 4, 2), at rest, with the static body and n_static shapes of statics (n,
 * 1 + n_static) pointers, stepped `substeps` times by h after the velocities targets (n, 4, 2);
 * the 4 positions into out (n, 8); the static body and shapes taken out again. */
static PyObject *plan_steps(PyObject *self, PyObject *args) {
    Py_ssize_t n, n_static, substeps;
    unsigned long long statics_at, positions_at, targets_at, out_at;
    int iterations;
    double slop, mass, radius, h;
    if (!PyArg_ParseTuple(args, "nKnKKidddndK", &n, &statics_at, &n_static, &positions_at,
                          &targets_at, &iterations, &slop, &mass, &radius, &substeps, &h,
                          &out_at))
        return NULL;
    if (!check_bound()) return NULL;
    void *const *statics = (void *const *)(uintptr_t)statics_at;
    const double *positions = (const double *)(uintptr_t)positions_at;
    const double *targets = (const double *)(uintptr_t)targets_at;
    double *out = (double *)(uintptr_t)out_at;
    for (Py_ssize_t i = 0; i < n; i++) {
        void *const *st = statics + (1 + n_static) * i;
        const double *p = positions + 2 * N_AGENTS * i;
        const double *t = targets + 2 * N_AGENTS * i;
        void *space = space_new();
        void *bodies[N_AGENTS], *shapes[N_AGENTS];
        for (int k = 0; k < N_AGENTS; k++) bodies[k] = body_new(mass, INFINITY);
        for (int k = 0; k < N_AGENTS; k++) shapes[k] = circle_new(bodies[k], radius, (cpVect){0.0, 0.0});
        set_iterations(space, iterations);
        set_slop(space, slop);
        for (int k = 0; k < N_AGENTS; k++) {
            set_position(bodies[k], (cpVect){p[2 * k], p[2 * k + 1]});
            add_body(space, bodies[k]);
            add_shape(space, shapes[k]);
        }
        add_body(space, st[0]);
        for (Py_ssize_t j = 0; j < n_static; j++) add_shape(space, st[1 + j]);
        for (int k = 0; k < N_AGENTS; k++) set_velocity(bodies[k], (cpVect){t[2 * k], t[2 * k + 1]});
        for (Py_ssize_t s = 0; s < substeps; s++) space_step(space, h);
        double *o = out + 2 * N_AGENTS * i;
        for (int k = 0; k < N_AGENTS; k++) {
            cpVect q = get_position(bodies[k]);
            o[2 * k] = q.x;
            o[2 * k + 1] = q.y;
        }
        for (Py_ssize_t j = 0; j < n_static; j++) remove_shape(space, st[1 + j]);
        remove_body(space, st[0]);
        space_free(space);
        for (int k = 0; k < N_AGENTS; k++) shape_free(shapes[k]);
        for (int k = 0; k < N_AGENTS; k++) body_free(bodies[k]);
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"bind", bind, METH_VARARGS, "bind(addresses): Chipmunk's functions, by address."},
    {"step_worlds", step_worlds, METH_VARARGS, "Step n worlds: see sim.physics.step_worlds."},
    {"plan_steps", plan_steps, METH_VARARGS, "n PlanningWorld.step_from: see sim.physics."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_chipmunk_loops", NULL, -1, methods};

PyMODINIT_FUNC PyInit__chipmunk_loops(void) { return PyModule_Create(&module); }
