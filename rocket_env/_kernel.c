/* rocket_env._kernel: the compiled integration of a control period and the env's step.
 *
 * This is the one integrator of the plant's control periods (rocket_env.periods.advance and
 * advance_batch, the single env, the vector env): it applies the tables that
 * rocket_env.periods.step_table builds from the equations (plant.system_matrices); it holds no
 * model of its own. Its arithmetic follows plant.rk4_step (the reference form of one RK4
 * piece with the exact flap-stop split, kept in Python for the tests) operation for
 * operation, except the order of the matrix-vector sums, so the two agree to rounding.
 *
 * A control period k of a Table is integrated in one of three ways (periods.advance's
 * docstring): the composed map when neither flap can reach a stop (a cheap bound from the
 * servo's own maps, then the substep ends); the composed map with a held flap's drive
 * replaced by c0 delta when a flap sits still on its stop pushed outward; else piece by
 * piece, each piece by its RK4 map unless a flap is on or crosses a stop, a crossing found on
 * the piece's cubic Hermite interpolant by bisection and the piece split there.
 *
 * Flight (csrc/flight.c) is one flight's env step, Batch (csrc/batch.c) the vector env's:
 * action check and scaling, the gain-mode lead filter, the period, the observation, reward
 * and info, with the same arithmetic as the step's Python oracle, tests/python_step.py
 * (tests/test_kernel.py holds the two to the bit). Both read their settings by name
 * (rocket_env.specs).
 *
 * Both run the same lane functions (the *_lanes of csrc/lanes.c and the parts before it). A
 * lane is one env; its state is held state-major, state s of lane l at x[s * xs + l]: the
 * vector env's (9, n) buffer, or one state (xs = 1, one lane). The vector env steps its envs in
 * runs of consecutive envs at one control step, every lane of a run through the same
 * arithmetic, which the compiler turns into vector instructions (the functions marked
 * VECTOR_CLONES are compiled for AVX-512 and AVX2 as well, picked when the module loads).
 * Nothing is reordered or fused (setup.py: -ffp-contract=off), so a lane's result does not
 * depend on the instructions or on its neighbours, and a vector env's env equals the single env
 * to the bit. A lane whose period needs a piece integrated or split takes that piece alone, by
 * the same functions.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

/* No multiply and add is fused (contracted) anywhere: setup.py gives gcc and clang
 * -ffp-contract=off, and these say it to the compilers that read them. */
#if defined(_MSC_VER)
#pragma fp_contract(off)
#elif defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

/* Functions compiled for the machine's vector instructions too, picked when the module loads
 * (the same arithmetic: nothing contracted). glibc's ifunc picks them; elsewhere (musl, other
 * systems and machines) they are compiled once, for the build's target. */
#if defined(__x86_64__) && defined(__linux__) && defined(__GLIBC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define VECTOR_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#endif
#endif
#ifndef VECTOR_CLONES
#define VECTOR_CLONES
#endif

/* The vector env steps its envs in runs: up to RUN consecutive envs at one row and plant
 * period (all of them, when the flights are nominal and started together), lane by lane. */
#define RUN 128
/* The lane functions (below) are inlined where they are called, so that each is compiled
 * for the vector instructions of the clone that calls it. */
#if defined(__GNUC__)
#define LANES static inline __attribute__((always_inline))
#elif defined(_MSC_VER)
#define LANES static __forceinline
#else
#define LANES static inline
#endif

/* A loop over the plant's pattern unrolled in full (its trip counts are constants). */
#if defined(__GNUC__) && !defined(__clang__)
#define UNROLLED _Pragma("GCC unroll 9")
#elif defined(__clang__)
#define UNROLLED _Pragma("unroll")
#else
#define UNROLLED
#endif

#define NS 9           /* states */
#define NN (NS * NS)   /* entries of A */
#define NA (NS + 2)    /* the continuous lead's augmented state: the plant's and two networks' */
#define MAX_SUBSTEPS 1000
#define MAX_PIECE_EDGES (MAX_SUBSTEPS + 3) /* a period's substep edges, a jump or two more */
#define STOP_MARGIN_FACTOR 8.0 /* periods.STOP_MARGIN_FACTOR */

static const int FLAPS[2] = {0, 4};
/* plant.DISTURBANCE_COLUMNS: (row of x', column of A, index in w) */
static const int DCOL[3][3] = {{6, 6, 0}, {8, 6, 0}, {3, 0, 1}};

/* The parts, in order: each reads what the ones before it define (setup.py lists them as
 * the extension's dependencies). */
#include "csrc/table.c"
#include "csrc/rk4_piece.c"
#include "csrc/rk4_map.c"
#include "csrc/lead.c"
#include "csrc/period.c"
#include "csrc/spec.c"
#include "csrc/rockets.c"
#include "csrc/rate_limit.c"
#include "csrc/rockets_type.c"
#include "csrc/profiles.c"
#include "csrc/spec_parse.c"
#include "csrc/lanes.c"
#include "csrc/disturbed.c"
#include "csrc/flight.c"
#include "csrc/batch.c"

/* ---------------------------------------------------------------------------------------- */
/* The module                                                                               */
static PyMethodDef kernel_functions[] = {
    {"rk4_maps", (PyCFunction)kernel_rk4_maps, METH_VARARGS,
     "rk4_maps(z, h)\n--\n\nThe RK4 step of ``z' = Z z`` of each piece as a matrix: ``z`` "
     "``(n, 3, M, M)`` its Z at the start, middle and end, ``h`` ``(n,)`` the lengths; "
     "returns ``(n, M, M)`` (periods._rk4_maps)."},
    {"crossings", (PyCFunction)kernel_crossings, METH_VARARGS,
     "crossings(d, m)\n--\n\nWhere a flap meets its stop in each interval, from its distances "
     "to the stop at the ends ``d`` ``(2, n)`` (``d[0] < 0 < d[1]``) and its scaled rates ``m`` "
     "``(2, n)``: ``(fast, bisected)``, the stop split's fraction found without bisection "
     "(-1 where that cannot vouch for it) and by bisection, each ``(n,)`` (for the tests)."},
    {"profiles", (PyCFunction)kernel_profiles, METH_VARARGS,
     "profiles(consts, dt, n_max)\n--\n\nAppendix A's flight profile of up to 128 rockets at "
     "once (rocket_env.profile.FlightProfile.from_params, rocket_env.profile.profile_lanes): "
     "``(n_grid, altitude, velocity, apogee, rail_exit)``."},
    {"interp_slopes", (PyCFunction)kernel_interp_slopes, METH_VARARGS,
     "interp_slopes(values, dt)\n--\n\nrocket_env.flights.interp_slopes of ``values`` "
     "``(N, lanes)`` on the grid ``dt * i``: ``(N, lanes)``, 0 on the last row."},
    {"flight_rows", (PyCFunction)kernel_flight_rows, METH_VARARGS,
     "flight_rows(t_ctrl, cmd, altitude, velocity, n_grid, dt, scales, rho)\n--\n\n"
     "rocket_env.flights.flight_rows of several flights: their profiles' altitude and "
     "velocity ``(N, lanes)`` on the grid ``dt * i`` (lane ``l``'s first ``n_grid[l]`` "
     "samples), read at the control times ``t_ctrl`` ``(n + 1,)``, with the commands ``cmd`` "
     "``(n + 1, 2)`` (rad), the air densities ``rho`` ``(lanes,)`` and the observation scales "
     "(roll error, pitch error, time, qbar): ``(obs_offset (lanes, n + 1, 10), info_table "
     "(lanes, n + 1, 6))``."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef kernel_module = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "The compiled integrator of the plant's control periods and the nominal env's step.", -1,
    kernel_functions};

/* A tuple of the names of a NULL-terminated key list (a new reference, or NULL). */
static PyObject *key_tuple(const char *const *keys) {
    Py_ssize_t n = 0;
    while (keys[n] != NULL) n++;
    PyObject *t = PyTuple_New(n);
    for (Py_ssize_t j = 0; t != NULL && j < n; j++) {
        PyObject *name = PyUnicode_FromString(keys[j]);
        if (name == NULL) {
            Py_CLEAR(t);
            break;
        }
        PyTuple_SET_ITEM(t, j, name);
    }
    return t;
}

PyMODINIT_FUNC PyInit__kernel(void) {
    import_array();
    if (!plant_pattern_is_stage_matrix()) {
        PyErr_SetString(PyExc_SystemError, "_kernel: PLANT_COLS is not stage_matrix's pattern");
        return NULL;
    }
    if (PyType_Ready(&TableType) < 0 || PyType_Ready(&FlightType) < 0 ||
        PyType_Ready(&BatchType) < 0 || PyType_Ready(&RocketsType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&kernel_module);
    if (m == NULL) return NULL;
    Py_INCREF(&TableType);
    if (PyModule_AddObject(m, "Table", (PyObject *)&TableType) < 0) {
        Py_DECREF(&TableType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&FlightType);
    if (PyModule_AddObject(m, "Flight", (PyObject *)&FlightType) < 0) {
        Py_DECREF(&FlightType);
        Py_DECREF(m);
        return NULL;
    }
    PyObject *kinds = Py_BuildValue("(sss)", FAULT_NAMES[0], FAULT_NAMES[1], FAULT_NAMES[2]);
    if (PyModule_AddObject(m, "FAULT_KINDS", kinds) < 0) {
        Py_XDECREF(kinds);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddObject(m, "FAR_ACTION", PyFloat_FromDouble(FAR_ACTION)) < 0 ||
        PyModule_AddStringConstant(m, "RAW_GAIN_WARNING", RAW_GAIN_WARNING) < 0 ||
        PyModule_AddIntConstant(m, "MAX_SUBSTEPS", MAX_SUBSTEPS) < 0 ||
        PyModule_AddIntConstant(m, "N_CONSTS", N_CONSTS) < 0 ||
        PyModule_AddIntConstant(m, "KEPT_PIECES_BYTES", (long)KEPT_PIECES_BYTES) < 0 ||
        PyModule_AddObject(m, "STOP_MARGIN_FACTOR", PyFloat_FromDouble(STOP_MARGIN_FACTOR)) < 0 ||
        PyModule_AddObject(m, "STEP_KEYS", key_tuple(STEP_KEYS)) < 0 ||
        PyModule_AddObject(m, "DIST_KEYS", key_tuple(DIST_KEYS)) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&BatchType);
    if (PyModule_AddObject(m, "Batch", (PyObject *)&BatchType) < 0) {
        Py_DECREF(&BatchType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&RocketsType);
    if (PyModule_AddObject(m, "Rockets", (PyObject *)&RocketsType) < 0) {
        Py_DECREF(&RocketsType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
