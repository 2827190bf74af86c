/* The networks' fixed input features (`learning.networks.ObservationFeatures`, `PolicyFeatures`,
 * `OpponentModel.embed_inputs`) in C for the rows an agent acts on: the same float32
 * operations, each correctly rounded, in the same order as the numpy code beside them
 * (`ObservationFeatures.numpy`, `PolicyFeatures.extend_numpy`), without numpy's cost per call,
 * which is most of the features' time on a few hundred rows. The distances stay torch's own
 * (`vector_norm`, which may fuse a multiply-add): the caller computes them between the two
 * calls. Built with -ffp-contract=off, so no multiply-add is fused here. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

#define OBS 14
#define FEATURES 27
#define ACTIONS 5
#define EMBED (FEATURES + ACTIONS)
#define PREDATORS 3
#define OBSTACLES 2
#define BODIES (PREDATORS + OBSTACLES)
#define POLICY 52

/* features(n, obs_at, prev_at, half, embed_at, bodies_at): for each of n rows, the
 * `ObservationFeatures` of obs (n, 14) float32 into embed[:, :27] of embed (n, 32) float32
 * (zeros: the caller's torch allocation), the one-hot previous action prev (n,) int64 into
 * embed[:, 27:] (none where prev < 0), and the bodies' offsets from the prey (n, 5, 2): the
 * predators' (zero where unseen), then the obstacles'. */
static PyObject *features(PyObject *self, PyObject *args) {
    Py_ssize_t n;
    unsigned long long obs_at, prev_at, embed_at, bodies_at;
    float half;
    if (!PyArg_ParseTuple(args, "nKKfKK", &n, &obs_at, &prev_at, &half, &embed_at, &bodies_at))
        return NULL;
    const float *obs = (const float *)(uintptr_t)obs_at;
    const int64_t *prev = (const int64_t *)(uintptr_t)prev_at;
    float *embed = (float *)(uintptr_t)embed_at, *bodies = (float *)(uintptr_t)bodies_at;
    for (Py_ssize_t i = 0; i < n; i++) {
        const float *o = obs + i * OBS;
        float *out = embed + i * EMBED, *body = bodies + i * BODIES * 2;
        for (int j = 0; j < OBS; j++) out[j] = o[j] / half;
        const float px = out[0], py = out[1];
        for (int k = 0; k < PREDATORS; k++) {
            const float x = out[4 + 2 * k], y = out[5 + 2 * k];
            const float seen = (fabsf(x) <= 1.0f && fabsf(y) <= 1.0f) ? 1.0f : 0.0f;
            out[14 + 2 * k] = body[2 * k] = (x - px) * seen;
            out[15 + 2 * k] = body[2 * k + 1] = (y - py) * seen;
            out[20 + k] = seen;
        }
        for (int m = 0; m < OBSTACLES; m++) {
            out[23 + 2 * m] = body[2 * (PREDATORS + m)] = out[10 + 2 * m] - px;
            out[24 + 2 * m] = body[2 * (PREDATORS + m) + 1] = out[11 + 2 * m] - py;
        }
        if (prev[i] >= 0 && prev[i] < ACTIONS) out[FEATURES + prev[i]] = 1.0f;
    }
    Py_RETURN_NONE;
}

/* numpy's np.maximum(a, b) of a float and a non-NaN bound: a NaN stays. */
static inline float at_least(float a, float b) { return a < b ? b : a; }

/* extend(n, base_at, stride, distance_at, reach, out_at): `PolicyFeatures.extend_numpy` of n
 * rows of base (the 27 features at the start of rows `stride` floats apart), with the bodies'
 * distances (n, 5) float32, into out (n, 52) float32. */
static PyObject *extend(PyObject *self, PyObject *args) {
    Py_ssize_t n, stride;
    unsigned long long base_at, distance_at, out_at;
    float reach;
    if (!PyArg_ParseTuple(args, "nKnKfK", &n, &base_at, &stride, &distance_at, &reach, &out_at))
        return NULL;
    const float *bases = (const float *)(uintptr_t)base_at;
    const float *distances = (const float *)(uintptr_t)distance_at;
    float *outs = (float *)(uintptr_t)out_at;
    for (Py_ssize_t i = 0; i < n; i++) {
        const float *base = bases + i * stride;
        float *out = outs + i * POLICY, d[BODIES], q[BODIES + 4], close_all[BODIES + 4];
        for (int j = 0; j < FEATURES; j++) out[j] = base[j];
        for (int j = 0; j < BODIES; j++) d[j] = q[j] = at_least(distances[i * BODIES + j], 1e-6f);
        q[BODIES] = 1.0f - base[0];
        q[BODIES + 1] = 1.0f - base[1];
        q[BODIES + 2] = 1.0f + base[0];
        q[BODIES + 3] = 1.0f + base[1];
        for (int j = 0; j < BODIES + 4; j++) close_all[j] = at_least(1.0f - q[j] / reach, 0.0f);
        float close[PREDATORS], unit[PREDATORS][2], key[PREDATORS];
        int order[PREDATORS];
        for (int k = 0; k < PREDATORS; k++) {
            close[k] = close_all[k] * base[20 + k];
            unit[k][0] = base[14 + 2 * k] / d[k];
            unit[k][1] = base[15 + 2 * k] / d[k];
            key[k] = -close[k];
            order[k] = k;
        }
        /* a stable ascending sort of -close (numpy's order: NaN last), by insertion */
        for (int a = 1; a < PREDATORS; a++) {
            int v = order[a], b = a;
            while (b > 0 && (key[v] < key[order[b - 1]] ||
                             (key[order[b - 1]] != key[order[b - 1]] && key[v] == key[v]))) {
                order[b] = order[b - 1];
                b--;
            }
            order[b] = v;
        }
        for (int j = 0; j < PREDATORS; j++) {
            const int k = order[j];
            float *p = out + 27 + 5 * j;
            p[0] = close[k];
            p[1] = unit[k][0];
            p[2] = unit[k][1];
            p[3] = close[k] * unit[k][0];
            p[4] = close[k] * unit[k][1];
        }
        for (int w = 0; w < 4; w++) out[42 + w] = close_all[BODIES + w];
        for (int m = 0; m < OBSTACLES; m++) {
            const float c = close_all[PREDATORS + m];
            out[46 + m] = c;
            out[48 + 2 * m] = base[23 + 2 * m] / d[PREDATORS + m] * c;
            out[49 + 2 * m] = base[24 + 2 * m] / d[PREDATORS + m] * c;
        }
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"features", features, METH_VARARGS, "ObservationFeatures and embed_inputs of n rows."},
    {"extend", extend, METH_VARARGS, "PolicyFeatures.extend_numpy of n rows."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_feature_loops", NULL, -1, methods};

PyMODINIT_FUNC PyInit__feature_loops(void) { return PyModule_Create(&module); }
