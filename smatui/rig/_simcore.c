/* The simulated rig's numeric core, compiled: the same arithmetic in the same order as the Python versions,
 * which stay the reference and run when this module is not built.
 *
 * Why C: the simulated rig has to run a 100-cycle trial at 20,000x real time or more (issue 14); these loops were
 * a fifth of every control period's instructions in the interpreter. tests/rig/test_simcore_compiled.py holds
 * each function to its Python version bit for bit. Built with floating-point contraction off, so no compiler
 * fuses a multiply and an add that Python rounds separately. Rebuild (pip install -e .) after editing.
 *
 * substeps(cache, q, n, temp, xi, tc, peak, xi_peak, hot_s, was_hot)
 *   -> (temp, xi, tc, peak, xi_peak, hot_s, was_hot, left)
 *   plant.py's _substeps_py: up to n Euler substeps of one wire, stopping right after a substep that ends a
 *   transformation cycle; left is the number of substeps still to run then, or -1 when all n ran without one.
 * readings(values, z, noise, step) -> tuple
 *   sim.py's _readings_py: each value plus its noise, quantised to the converter's step (round half to even).
 */
#if defined(_MSC_VER)
#pragma fp_contract(off)
#elif defined(__clang__)
#pragma STDC FP_CONTRACT OFF /* gcc has no such pragma: setup.py passes -ffp-contract=off */
#endif
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

/* Fields of WirePlant's step cache (plant.py, _make_step_cache), in order. */
enum {
    C_N, C_H, C_TC_GAIN, C_T50_HEAT, C_T50_COOL, C_Q_HEAT, C_R_DROP, C_K_CONV, C_K_NL, C_LATENT, C_W_HEAT, C_W_COOL,
    C_T_ROOM, C_FIELDS
};

static int as_double(PyObject *obj, double *out) {
    *out = PyFloat_AsDouble(obj);
    return !(*out == -1.0 && PyErr_Occurred());
}

/* Item i of a list as a double. The item is held while it converts: a number's own __float__ may run any code,
 * even code that empties the list, and the list is checked again before every item for the same reason. */
static int list_item_as_double(PyObject *list, Py_ssize_t i, double *out) {
    if (i >= PyList_GET_SIZE(list)) {
        PyErr_SetString(PyExc_RuntimeError, "readings(): a list changed size while it was read");
        return 0;
    }
    PyObject *item = PyList_GET_ITEM(list, i);
    Py_INCREF(item);
    int ok = as_double(item, out);
    Py_DECREF(item);
    return ok;
}

/* Python's x / y raises on a zero divisor; so does this, instead of giving inf. */
static int divide(double x, double y, double *out) {
    if (y == 0.0) {
        PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
        return 0;
    }
    *out = x / y;
    return 1;
}

/* The transformation's logistic, cut off where it is 0 or 1 to double precision, as in plant.py. */
static double logistic(double x) { return x < -40.0 ? 0.0 : x > 40.0 ? 1.0 : 1.0 / (1.0 + exp(-x)); }

static PyObject *substeps(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 10) {
        PyErr_Format(PyExc_TypeError, "substeps() takes 10 arguments (%zd given)", nargs);
        return NULL;
    }
    PyObject *cache = args[0];
    if (!PyTuple_Check(cache) || PyTuple_GET_SIZE(cache) != C_FIELDS) {
        PyErr_Format(PyExc_TypeError, "substeps() needs the plant's step cache, a tuple of %d values", C_FIELDS);
        return NULL;
    }
    double c[C_FIELDS];
    for (int i = 1; i < C_FIELDS; i++) {
        if (!as_double(PyTuple_GET_ITEM(cache, i), &c[i])) return NULL;
    }
    double q, temp, xi, tc, peak, xi_peak, hot_s;
    long n = PyLong_AsLong(args[2]);
    if (n == -1 && PyErr_Occurred()) return NULL;
    if (!as_double(args[1], &q) || !as_double(args[3], &temp) || !as_double(args[4], &xi) ||
        !as_double(args[5], &tc) || !as_double(args[6], &peak) || !as_double(args[7], &xi_peak) ||
        !as_double(args[8], &hot_s))
        return NULL;
    int was_hot = PyObject_IsTrue(args[9]);
    if (was_hot < 0) return NULL;

    const double h = c[C_H], tc_gain = c[C_TC_GAIN], t50_h = c[C_T50_HEAT], t50_c = c[C_T50_COOL];
    const double r_drop = c[C_R_DROP], k_conv = c[C_K_CONV], k_nl = c[C_K_NL], latent = c[C_LATENT];
    const double w_heat = c[C_W_HEAT], w_cool = c[C_W_COOL], t_room = c[C_T_ROOM];
    long left = -1;
    for (long i = 0; i < n; i++) {
        double dtr = temp - t_room;
        double power, x;
        if (!divide(q, 1.0 - r_drop * xi, &power)) return NULL;
        double cooling = k_conv * dtr * (1.0 + k_nl * (dtr > 0.0 ? dtr : 0.0));
        double new_temp = temp + h * (power - cooling);
        if (!divide(new_temp - t50_h, w_heat, &x)) return NULL;
        double xi_heat = logistic(x), new_xi;
        if (xi_heat > xi) {
            new_xi = xi_heat;
        } else {
            if (!divide(new_temp - t50_c, w_cool, &x)) return NULL;
            double xi_cool = logistic(x);
            new_xi = xi_cool < xi ? xi_cool : xi;
        }
        new_temp -= latent * (new_xi - xi);
        xi = new_xi;
        temp = new_temp;
        tc += (temp - tc) * tc_gain;
        if (temp > peak) peak = temp;
        if (xi > xi_peak) xi_peak = xi;
        hot_s += xi * h;
        if (xi > 0.15) {
            was_hot = 1;
        } else if (was_hot && xi < 0.05) {
            left = n - i - 1;
            break;
        }
    }
    const double values[6] = {temp, xi, tc, peak, xi_peak, hot_s};
    PyObject *result = PyTuple_New(8);
    if (result == NULL) return NULL;
    for (int i = 0; i < 6; i++) {
        PyObject *value = PyFloat_FromDouble(values[i]);
        if (value == NULL) {
            Py_DECREF(result);
            return NULL;
        }
        PyTuple_SET_ITEM(result, i, value);
    }
    PyTuple_SET_ITEM(result, 6, PyBool_FromLong(was_hot));
    PyObject *left_obj = PyLong_FromLong(left);
    if (left_obj == NULL) {
        Py_DECREF(result);
        return NULL;
    }
    PyTuple_SET_ITEM(result, 7, left_obj);
    return result;
}

/* Adding and taking away 1.5 * 2**52 rounds a double half-to-even to an integer (sim.py's ROUND_MAGIC). */
static const double ROUND_MAGIC = 6755399441055744.0;

static PyObject *readings(PyObject *module, PyObject *const *args, Py_ssize_t nargs) {
    (void)module;
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "readings() takes 4 arguments (%zd given)", nargs);
        return NULL;
    }
    PyObject *values = args[0], *z = args[1];
    if (!PyList_Check(values) || !PyList_Check(z)) {
        PyErr_SetString(PyExc_TypeError, "readings() needs the values and the normals as lists");
        return NULL;
    }
    double noise, step;
    if (!as_double(args[2], &noise) || !as_double(args[3], &step)) return NULL;
    /* As zip() does in the Python version: as many readings as the shorter list has items. */
    Py_ssize_t n = PyList_GET_SIZE(values) < PyList_GET_SIZE(z) ? PyList_GET_SIZE(values) : PyList_GET_SIZE(z);
    PyObject *result = PyTuple_New(n);
    if (result == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        double value, zi, scaled;
        if (!list_item_as_double(values, i, &value) || !list_item_as_double(z, i, &zi) ||
            !divide(value + zi * noise, step, &scaled)) {
            Py_DECREF(result);
            return NULL;
        }
        scaled = scaled + ROUND_MAGIC;
        scaled = scaled - ROUND_MAGIC;
        PyObject *reading = PyFloat_FromDouble(scaled * step);
        if (reading == NULL) {
            Py_DECREF(result);
            return NULL;
        }
        PyTuple_SET_ITEM(result, i, reading);
    }
    return result;
}

static PyMethodDef methods[] = {
    {"substeps", (PyCFunction)(void (*)(void))substeps, METH_FASTCALL,
     "substeps(cache, q, n, temp, xi, tc, peak, xi_peak, hot_s, was_hot) -> the state after up to n substeps, "
     "and the substeps left after a cycle ended (-1: none ended)"},
    {"readings", (PyCFunction)(void (*)(void))readings, METH_FASTCALL,
     "readings(values, z, noise, step) -> each value plus its noise, quantised to the step (see sim.py)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_simcore", "The simulated rig's numeric core, compiled (see plant.py, sim.py).", 0, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__simcore(void) { return PyModuleDef_Init(&module_def); }
