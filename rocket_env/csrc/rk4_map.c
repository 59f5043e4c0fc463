/* A part of rocket_env/_kernel.c, which includes its parts in order into one translation
 * unit: not compiled alone. */

/* ---------------------------------------------------------------------------------------- */
/* A piece's RK4 map (periods._rk4_maps)                                                    */

#define MAX_AUG (NS + 2) /* the largest augmented system: the plant's states and 2 inputs */

/* The RK4 step of z' = Z z as a matrix, for one piece of length h: z the M numbers of
 * (x, e) with e held, `z3` its Z at the stage start, middle and end (3 x M x M, row-major);
 * out = I + h/6 (k1 + 2 k2 + 2 k3 + k4), k1 = Z0, k2 = Z1 (I + h/2 k1), k3 = Z1 (I + h/2 k2),
 * k4 = Z2 (I + h k3): the one arithmetic of every piece's map, whether tabulated
 * (periods.step_table) or made for a period when it is flown (stack_period). */
static void rk4_map(const double *z3, int M, double h, double *out) {
    double k1[MAX_AUG * MAX_AUG], k2[MAX_AUG * MAX_AUG], k3[MAX_AUG * MAX_AUG],
        k4[MAX_AUG * MAX_AUG], y[MAX_AUG * MAX_AUG];
    const int MM = M * M;
    const double half = 0.5 * h;
    const double *z0 = z3, *zh = z3 + MM, *z1 = z3 + 2 * MM;
    double *ks[3] = {k2, k3, k4};
    const double *zs[3] = {zh, zh, z1}, *prev[3] = {k1, k2, k3};
    const double steps[3] = {half, half, h};
    memcpy(k1, z0, MM * sizeof(double));
    for (int q = 0; q < 3; q++) {
        for (int i = 0; i < M; i++) /* y = I + step * k_prev */
            for (int j = 0; j < M; j++)
                y[i * M + j] = (i == j ? 1.0 : 0.0) + steps[q] * prev[q][i * M + j];
        for (int i = 0; i < M; i++) /* k = Z y */
            for (int j = 0; j < M; j++) {
                double s = 0.0;
                for (int p = 0; p < M; p++) s += zs[q][i * M + p] * y[p * M + j];
                ks[q][i * M + j] = s;
            }
    }
    const double h6 = h / 6.0;
    for (int i = 0; i < M; i++)
        for (int j = 0; j < M; j++) {
            int e = i * M + j;
            out[e] = (i == j ? 1.0 : 0.0) + h6 * (k1[e] + 2.0 * k2[e] + 2.0 * k3[e] + k4[e]);
        }
}

/* rk4_maps(z, h): rk4_map of each piece, z (n, 3, M, M) and h (n,) -> (n, M, M). */
static PyObject *kernel_rk4_maps(PyObject *Py_UNUSED(module), PyObject *args) {
    PyObject *z_o, *h_o;
    if (!PyArg_ParseTuple(args, "OO", &z_o, &h_o)) return NULL;
    PyArrayObject *z = (PyArrayObject *)PyArray_FROMANY(z_o, NPY_DOUBLE, 4, 4, NPY_ARRAY_IN_ARRAY);
    PyArrayObject *h = z ? (PyArrayObject *)PyArray_FROMANY(h_o, NPY_DOUBLE, 1, 1,
                                                            NPY_ARRAY_IN_ARRAY)
                         : NULL;
    PyArrayObject *out = NULL;
    if (h == NULL) goto done;
    npy_intp n = PyArray_DIM(z, 0), M = PyArray_DIM(z, 2);
    if (PyArray_DIM(z, 1) != 3 || PyArray_DIM(z, 3) != M || M < 1 || M > MAX_AUG ||
        PyArray_DIM(h, 0) != n) {
        PyErr_SetString(PyExc_ValueError, "rk4_maps: z must be (n, 3, M, M) with M <= 11, h (n,)");
        goto done;
    }
    npy_intp dims[3] = {n, M, M};
    out = (PyArrayObject *)PyArray_SimpleNew(3, dims, NPY_DOUBLE);
    if (out == NULL) goto done;
    const double *zd = (const double *)PyArray_DATA(z), *hd = (const double *)PyArray_DATA(h);
    double *od = (double *)PyArray_DATA(out);
    for (npy_intp j = 0; j < n; j++) rk4_map(zd + j * 3 * M * M, (int)M, hd[j], od + j * M * M);
done:
    Py_XDECREF(z);
    Py_XDECREF(h);
    return (PyObject *)out;
}
