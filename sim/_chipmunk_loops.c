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
static void *(*body_new_static)(void);
static void *(*segment_new)(void *, cpVect, cpVect, double);
static void (*set_friction)(void *, double);
static void (*set_elasticity)(void *, double);
static void (*set_collision_type)(void *, uintptr_t);
static void (*set_gravity)(void *, cpVect);
typedef void (*callback)(void *, void *, void *);
typedef struct {
    uintptr_t type_a, type_b;
    callback begin, pre_solve, post_solve, separate;
    void *data;
} Handler; /* Munk2D's cpCollisionHandler */
static Handler *(*add_handler)(void *, uintptr_t, uintptr_t);
static int bound = 0;

#define N_AGENTS 4

#define N_BOUND 24

/* bind(addresses): the 24 function addresses, in the order of `sim.physics._BOUND`. */
static PyObject *bind(PyObject *self, PyObject *args) {
    PyObject *seq;
    unsigned long long a[N_BOUND];
    if (!PyArg_ParseTuple(args, "O", &seq)) return NULL;
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) != N_BOUND) {
        PyErr_SetString(PyExc_ValueError, "bind takes a tuple of 24 addresses");
        return NULL;
    }
    for (int i = 0; i < N_BOUND; i++) {
        a[i] = PyLong_AsUnsignedLongLong(PyTuple_GET_ITEM(seq, i));
        if (PyErr_Occurred()) return NULL;
    }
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
    body_new_static = (void *(*)(void))(uintptr_t)a[17];
    segment_new = (void *(*)(void *, cpVect, cpVect, double))(uintptr_t)a[18];
    set_friction = (void (*)(void *, double))(uintptr_t)a[19];
    set_elasticity = (void (*)(void *, double))(uintptr_t)a[20];
    set_collision_type = (void (*)(void *, uintptr_t))(uintptr_t)a[21];
    set_gravity = (void (*)(void *, cpVect))(uintptr_t)a[22];
    add_handler = (Handler * (*)(void *, uintptr_t, uintptr_t))(uintptr_t) a[23];
    bound = 1;
    Py_RETURN_NONE;
}

static int check_bound(void) {
    if (!bound) PyErr_SetString(PyExc_RuntimeError, "_chipmunk_loops.bind was not called");
    return bound;
}

/* One step of a space: its 4 bodies' velocities set to t (4, 2), `substeps` steps of h, and
 * their positions written to o (4, 2). */
static void advance(void *space, void *const *bodies, const double *t, Py_ssize_t substeps,
                    double h, double *o) {
    for (int k = 0; k < N_AGENTS; k++) set_velocity(bodies[k], (cpVect){t[2 * k], t[2 * k + 1]});
    for (Py_ssize_t s = 0; s < substeps; s++) space_step(space, h);
    for (int k = 0; k < N_AGENTS; k++) {
        cpVect p = get_position(bodies[k]);
        o[2 * k] = p.x;
        o[2 * k + 1] = p.y;
    }
}

/* A world: `sim.physics.PhysicsWorld`'s Chipmunk objects, and its contact flags, which the
 * collision handlers of the prey and each predator keep (as `PhysicsWorld._begin` and
 * `_separate` do). */
#define N_PREDATORS 3
#define N_OBSTACLES 2
#define N_WALLS 4
#define N_STATIC (N_OBSTACLES + N_WALLS)
typedef struct World World;
typedef struct {
    World *world;
    int k;
} Slot;
struct World {
    void *space, *static_body, *bodies[N_AGENTS], *shapes[N_AGENTS], *static_shapes[N_STATIC];
    char touching[N_PREDATORS], hits[N_PREDATORS];
    Slot slots[N_PREDATORS];
};

static void on_begin(void *arbiter, void *space, void *data) {
    Slot *slot = (Slot *)data;
    slot->world->touching[slot->k] = 1;
    slot->world->hits[slot->k] = 1;
}

static void on_separate(void *arbiter, void *space, void *data) {
    Slot *slot = (Slot *)data;
    slot->world->touching[slot->k] = 0;
}

static World *as_world(unsigned long long handle) { return (World *)(uintptr_t)handle; }

/* build_world(positions, velocities, statics, touching, mass, radius, iterations, slop):
 * the Chipmunk calls of `PhysicsWorld.__init__`, in its order: the space; each agent's body
 * (at positions (4, 2), moving at velocities (4, 2)) and circle; the static body, the two
 * obstacles and four walls of statics (x, y, R twice, then ax, ay, bx, by, r four times);
 * the three collision handlers. touching: bit k, predator k touches the prey. Returns the
 * world's handle (free it with free_world). */
static PyObject *build_world(PyObject *self, PyObject *args) {
    unsigned long long positions_at, velocities_at, statics_at;
    int touching, iterations;
    double mass, radius, slop;
    if (!PyArg_ParseTuple(args, "KKKiddid", &positions_at, &velocities_at, &statics_at,
                          &touching, &mass, &radius, &iterations, &slop))
        return NULL;
    if (!check_bound()) return NULL;
    const double *p = (const double *)(uintptr_t)positions_at;
    const double *v = (const double *)(uintptr_t)velocities_at;
    const double *st = (const double *)(uintptr_t)statics_at;
    World *w = (World *)PyMem_Calloc(1, sizeof(World));
    if (w == NULL) return PyErr_NoMemory();
    w->space = space_new();
    set_gravity(w->space, (cpVect){0.0, 0.0});
    set_iterations(w->space, iterations);
    set_slop(w->space, slop);
    for (int i = 0; i < N_AGENTS; i++) {
        void *body = w->bodies[i] = body_new(mass, INFINITY);
        set_position(body, (cpVect){p[2 * i], p[2 * i + 1]});
        set_velocity(body, (cpVect){v[2 * i], v[2 * i + 1]});
        void *shape = w->shapes[i] = circle_new(body, radius, (cpVect){0.0, 0.0});
        set_friction(shape, 0.0);
        set_elasticity(shape, 0.0);
        set_collision_type(shape, (uintptr_t)(i + 1)); /* prey 1, predators 2-4 */
        add_body(w->space, body);
        add_shape(w->space, shape);
    }
    w->static_body = body_new_static();
    add_body(w->space, w->static_body);
    for (int j = 0; j < N_STATIC; j++) {
        void *shape;
        if (j < N_OBSTACLES) {
            const double *c = st + 3 * j;
            shape = circle_new(w->static_body, c[2], (cpVect){c[0], c[1]});
        } else {
            const double *s = st + 3 * N_OBSTACLES + 5 * (j - N_OBSTACLES);
            shape = segment_new(w->static_body, (cpVect){s[0], s[1]}, (cpVect){s[2], s[3]}, s[4]);
        }
        w->static_shapes[j] = shape;
        set_friction(shape, 0.0);
        set_elasticity(shape, 0.0);
        add_shape(w->space, shape);
    }
    for (int k = 0; k < N_PREDATORS; k++) {
        w->touching[k] = w->hits[k] = (touching >> k) & 1;
        w->slots[k] = (Slot){w, k};
        Handler *h = add_handler(w->space, 1, (uintptr_t)(k + 2));
        h->begin = on_begin;
        h->separate = on_separate;
        h->data = &w->slots[k];
    }
    return PyLong_FromUnsignedLongLong((unsigned long long)(uintptr_t)w);
}

/* free_world(handle): take every shape and body out of the space (as Pymunk's own space
 * finaliser does), free the space, then them. */
static PyObject *free_world(PyObject *self, PyObject *args) {
    unsigned long long handle;
    if (!PyArg_ParseTuple(args, "K", &handle)) return NULL;
    World *w = as_world(handle);
    for (int j = 0; j < N_STATIC; j++) remove_shape(w->space, w->static_shapes[j]);
    for (int i = 0; i < N_AGENTS; i++) remove_shape(w->space, w->shapes[i]);
    for (int i = 0; i < N_AGENTS; i++) remove_body(w->space, w->bodies[i]);
    remove_body(w->space, w->static_body);
    space_free(w->space);
    for (int j = 0; j < N_STATIC; j++) shape_free(w->static_shapes[j]);
    for (int i = 0; i < N_AGENTS; i++) shape_free(w->shapes[i]);
    for (int i = 0; i < N_AGENTS; i++) body_free(w->bodies[i]);
    body_free(w->static_body);
    PyMem_Free(w);
    Py_RETURN_NONE;
}

/* pointers(handle): the addresses of the world's space and of its 4 bodies. */
static PyObject *pointers(PyObject *self, PyObject *args) {
    unsigned long long handle;
    if (!PyArg_ParseTuple(args, "K", &handle)) return NULL;
    World *w = as_world(handle);
    return Py_BuildValue("(KKKKK)", (unsigned long long)(uintptr_t)w->space,
                         (unsigned long long)(uintptr_t)w->bodies[0],
                         (unsigned long long)(uintptr_t)w->bodies[1],
                         (unsigned long long)(uintptr_t)w->bodies[2],
                         (unsigned long long)(uintptr_t)w->bodies[3]);
}

static PyObject *flags(const char *f) {
    return Py_BuildValue("[NNN]", PyBool_FromLong(f[0]), PyBool_FromLong(f[1]),
                         PyBool_FromLong(f[2]));
}

/* touching(handle): which predators touch the prey now, as 3 bools. */
static PyObject *touching(PyObject *self, PyObject *args) {
    unsigned long long handle;
    if (!PyArg_ParseTuple(args, "K", &handle)) return NULL;
    return flags(as_world(handle)->touching);
}

/* take_hits(handle): which predators touched the prey since the last take (a contact that
 * went on counts), as 3 bools; the next count starts from those touching now. */
static PyObject *take_hits(PyObject *self, PyObject *args) {
    unsigned long long handle;
    if (!PyArg_ParseTuple(args, "K", &handle)) return NULL;
    World *w = as_world(handle);
    PyObject *out = flags(w->hits);
    for (int k = 0; k < N_PREDATORS; k++) w->hits[k] = w->touching[k];
    return out;
}

/* step_worlds(n, worlds, targets, substeps, h, out, hits): for each of n worlds (handles),
 * set its 4 bodies' velocities to targets (n, 4, 2), take `substeps` steps of h, and write
 * the 4 bodies' positions and body 0's velocity into out (n, 10), and into hits (n, 3) which
 * predators touched the prey (`take_hits`). Arrays are addresses of contiguous buffers. */
static PyObject *step_worlds(PyObject *self, PyObject *args) {
    Py_ssize_t n, substeps;
    unsigned long long worlds_at, targets_at, out_at, hits_at;
    double h;
    if (!PyArg_ParseTuple(args, "nKKndKK", &n, &worlds_at, &targets_at, &substeps, &h, &out_at,
                          &hits_at))
        return NULL;
    if (!check_bound()) return NULL;
    const unsigned long long *worlds = (const unsigned long long *)(uintptr_t)worlds_at;
    const double *targets = (const double *)(uintptr_t)targets_at;
    double *out = (double *)(uintptr_t)out_at;
    char *hits = (char *)(uintptr_t)hits_at;
    for (Py_ssize_t i = 0; i < n; i++) {
        World *w = as_world(worlds[i]);
        double *o = out + (2 * N_AGENTS + 2) * i;
        advance(w->space, w->bodies, targets + 2 * N_AGENTS * i, substeps, h, o);
        cpVect v = get_velocity(w->bodies[0]);
        o[2 * N_AGENTS] = v.x;
        o[2 * N_AGENTS + 1] = v.y;
        for (int k = 0; k < N_PREDATORS; k++) {
            hits[N_PREDATORS * i + k] = w->hits[k];
            w->hits[k] = w->touching[k];
        }
    }
    Py_RETURN_NONE;
}

/* The space every plan_steps row is stepped in. A row adds its bodies and shapes and takes
 * them all out again; what the space then keeps (its pools, its stamps, its contact buffers,
 * the sizes of its hash sets) changes no motion, so each row moves as in a new space, without
 * the cost of building one (see `sim.physics.PlanningWorld`). Rows add 10 shapes each, so the
 * agents' hash ids fall in the same bins of the broad phase's leaf set (5 of them) every row
 * and its leaves are visited in the same order as in a new space. */
static void *plan_space = NULL;

/* plan_steps(n, statics, n_static, positions, targets, iterations, slop, mass, radius,
 * substeps, h, out): n times `PlanningWorld.step_from`: new bodies at positions (n, 4, 2),
 * at rest, with the static body and n_static shapes of statics (n, 1 + n_static) pointers,
 * stepped `substeps` times by h after the velocities targets (n, 4, 2); the 4 positions into
 * out (n, 8); every body and shape taken out of the space again. */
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
    if (plan_space == NULL) plan_space = space_new();
    void *space = plan_space;
    set_iterations(space, iterations);
    set_slop(space, slop);
    for (Py_ssize_t i = 0; i < n; i++) {
        void *const *st = statics + (1 + n_static) * i;
        const double *p = positions + 2 * N_AGENTS * i;
        void *bodies[N_AGENTS], *shapes[N_AGENTS];
        for (int k = 0; k < N_AGENTS; k++) bodies[k] = body_new(mass, INFINITY);
        for (int k = 0; k < N_AGENTS; k++) shapes[k] = circle_new(bodies[k], radius, (cpVect){0.0, 0.0});
        for (int k = 0; k < N_AGENTS; k++) {
            set_position(bodies[k], (cpVect){p[2 * k], p[2 * k + 1]});
            add_body(space, bodies[k]);
            add_shape(space, shapes[k]);
        }
        add_body(space, st[0]);
        for (Py_ssize_t j = 0; j < n_static; j++) add_shape(space, st[1 + j]);
        advance(space, bodies, targets + 2 * N_AGENTS * i, substeps, h, out + 2 * N_AGENTS * i);
        for (Py_ssize_t j = 0; j < n_static; j++) remove_shape(space, st[1 + j]);
        remove_body(space, st[0]);
        for (int k = 0; k < N_AGENTS; k++) remove_shape(space, shapes[k]);
        for (int k = 0; k < N_AGENTS; k++) remove_body(space, bodies[k]);
        for (int k = 0; k < N_AGENTS; k++) shape_free(shapes[k]);
        for (int k = 0; k < N_AGENTS; k++) body_free(bodies[k]);
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"bind", bind, METH_VARARGS, "bind(addresses): Chipmunk's functions, by address."},
    {"build_world", build_world, METH_VARARGS, "A world's Chipmunk objects: see the source."},
    {"free_world", free_world, METH_VARARGS, "Free a world of build_world."},
    {"pointers", pointers, METH_VARARGS, "A world's space and bodies, by address."},
    {"touching", touching, METH_VARARGS, "Which predators touch the prey now."},
    {"take_hits", take_hits, METH_VARARGS, "Which predators touched the prey since the last take."},
    {"step_worlds", step_worlds, METH_VARARGS, "Step n worlds: see sim.physics.step_worlds."},
    {"plan_steps", plan_steps, METH_VARARGS, "n PlanningWorld.step_from: see sim.physics."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_chipmunk_loops", NULL, -1, methods};

PyMODINIT_FUNC PyInit__chipmunk_loops(void) { return PyModule_Create(&module); }
