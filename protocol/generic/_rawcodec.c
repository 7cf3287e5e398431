/* protocol.generic._rawcodec: the C twin of _binary_fast for "raw" binary output sections.
 *
 * A section is raw when every chunk names a property (no const, no root node, no string) and sends
 * its value unchanged: double and float chunks with factor 1 and offset +0, and bool chunks; an
 * optional fixed footer (magic or length) and no wrapper. The testbed's own state protocol is one.
 *
 * RawCodec(nodes, kinds, big_endian, footer, fallback_encode, fallback_decode)
 *   nodes     tuple of str, one per chunk (the property path; a node may repeat)
 *   kinds     bytes, one per chunk: b'd' double, b'f' float, b'?' bool
 *   footer    bytes appended on encode and expected at the end on decode (b'' for none)
 *   fallback_* the generated Python functions, called for anything this code does not take
 *
 * encode(values) takes an exact dict holding exactly the nodes (len check plus one lookup each)
 * whose values are exact float, exact int or bool. It writes what FlightGear writes: a double as
 * "0 + x * 1" (so -0.0 goes out as +0.0), a float as float32(0 + float32(x) * 1) (round to
 * nearest, overflow to inf, as the x86-64 FPU does), a bool as one byte 0/1 (a number: non-zero,
 * NaN included, is 1, as getBoolValue of a double property). Anything else (a missing key, a str, a numpy scalar, an int too big for a
 * double...) goes to fallback_encode, which takes or refuses it exactly as before.
 *
 * decode(data, current=None) takes bytes of the exact record size whose footer matches and returns
 * a new dict in chunk order (a repeated node keeps its first place and its last value); anything
 * else goes to fallback_decode, which says what is wrong. ``current`` is accepted and ignored, as
 * the output direction's decode does.
 *
 * encode_sources(sources, extras) writes the same bytes without a dict in between, for a caller
 * that reads its values from callables (the fdm_server reads JSBSim property nodes): sources is a
 * tuple with one item per chunk, either (getter, scale), whose value is getter() * scale + 0.0
 * computed as Python computes it (getter() must return an exact float), or an int k, whose value
 * is extras[k] (an exact float, int or bool). Each value is then written as encode writes it, so
 * the result equals encode({node: value}). Anything else raises (TypeError, IndexError) and
 * nothing falls back: the caller has the dict path.
 *
 * Input mode (keywords min_size, the record length, and clip, one item per chunk: None or a
 * (lo, hi) pair of floats) decodes what FlightGear sets from a datagram sent to an <input> section
 * of the same kind of chunks, none relative or wrapping: 0.0 + x (so -0.0 reads +0.0), then
 * clipped to [lo, hi] with C's comparisons (NaN passes), as FlightGear's updateValue does; a
 * datagram longer than the record is read from its start, a shorter one goes to fallback_decode.
 * encode is then always the fallback's (what FlightGear reads back is the generated function's).
 *
 * decode_tuple(data) returns the values decode would put in its dict as a tuple in chunk order
 * (a repeated node appears at each of its chunks), or None for anything decode hands its fallback:
 * the caller then decodes the ordinary way, which says what is wrong. For a receiver that turns
 * every datagram into its own object (the agents' AircraftState) without a dict in between.
 *
 * The tests check this against the generated path and the reference path on random values.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#if PY_VERSION_HEX < 0x030D0000
#define NEW_DICT(n) _PyDict_NewPresized(n) /* exported through CPython 3.12 */
#else
#define NEW_DICT(n) PyDict_New()
#endif

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;           /* chunks */
    PyObject **nodes;       /* n strong references */
    char *kinds;            /* n bytes: 'd', 'f', '?' */
    Py_ssize_t *offsets;    /* byte offset of each chunk */
    Py_ssize_t distinct;    /* distinct nodes: the dict size encode requires */
    Py_ssize_t body;        /* record bytes without the footer */
    int le;                 /* 1: little-endian, 0: network order */
    char *footer;
    Py_ssize_t footer_len;
    PyObject *fallback_encode;
    PyObject *fallback_decode;
    Py_ssize_t min_size;    /* input mode: the record length a datagram needs at least; -1: output */
    double *lo, *hi;        /* input mode: each chunk's clip bounds, where clipped[i] */
    char *clipped;
} RawCodec;

/* The fallbacks are generated functions whose globals reach the Python codec object, which holds
 * this object's bound methods: a reference cycle, so the type takes part in garbage collection. */
static int
RawCodec_traverse(RawCodec *self, visitproc visit, void *arg)
{
    Py_VISIT(self->fallback_encode);
    Py_VISIT(self->fallback_decode);
    return 0;
}

static int
RawCodec_clear(RawCodec *self)
{
    Py_CLEAR(self->fallback_encode);
    Py_CLEAR(self->fallback_decode);
    return 0;
}

static void
RawCodec_dealloc(RawCodec *self)
{
    PyObject_GC_UnTrack(self);
    RawCodec_clear(self);
    if (self->nodes != NULL) {
        for (Py_ssize_t i = 0; i < self->n; i++) {
            Py_XDECREF(self->nodes[i]);
        }
        PyMem_Free(self->nodes);
    }
    PyMem_Free(self->kinds);
    PyMem_Free(self->offsets);
    PyMem_Free(self->footer);
    PyMem_Free(self->lo);
    PyMem_Free(self->hi);
    PyMem_Free(self->clipped);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int
RawCodec_init(RawCodec *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"nodes", "kinds", "big_endian", "footer", "fallback_encode",
                             "fallback_decode", "clip", "min_size", NULL};
    PyObject *nodes, *fallback_encode, *fallback_decode, *clip = Py_None;
    const char *kinds, *footer;
    Py_ssize_t nkinds, footer_len, min_size = -1;
    int big_endian;
    if (self->nodes != NULL) {
        PyErr_SetString(PyExc_TypeError, "RawCodec is initialised once");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!y#py#OO|$On", kwlist, &PyTuple_Type, &nodes,
                                     &kinds, &nkinds, &big_endian, &footer, &footer_len,
                                     &fallback_encode, &fallback_decode, &clip, &min_size)) {
        return -1;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(nodes);
    if (n != nkinds || n == 0) {
        PyErr_SetString(PyExc_ValueError, "nodes and kinds need the same, non-zero length");
        return -1;
    }
    if (!PyCallable_Check(fallback_encode) || !PyCallable_Check(fallback_decode)) {
        PyErr_SetString(PyExc_TypeError, "the fallbacks must be callable");
        return -1;
    }
    self->nodes = PyMem_Calloc((size_t)n, sizeof(PyObject *));
    self->kinds = PyMem_Malloc((size_t)n);
    self->offsets = PyMem_Malloc((size_t)n * sizeof(Py_ssize_t));
    self->footer = PyMem_Malloc(footer_len > 0 ? (size_t)footer_len : 1);
    if (self->nodes == NULL || self->kinds == NULL || self->offsets == NULL || self->footer == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    self->n = n;
    PyObject *seen = PySet_New(NULL);
    if (seen == NULL) {
        return -1;
    }
    Py_ssize_t pos = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *node = PyTuple_GET_ITEM(nodes, i);
        if (!PyUnicode_CheckExact(node)) {
            PyErr_SetString(PyExc_TypeError, "every node must be a str");
            Py_DECREF(seen);
            return -1;
        }
        Py_INCREF(node);
        self->nodes[i] = node;
        if (PySet_Add(seen, node) < 0) {
            Py_DECREF(seen);
            return -1;
        }
        char kind = kinds[i];
        self->kinds[i] = kind;
        self->offsets[i] = pos;
        if (kind == 'd') {
            pos += 8;
        } else if (kind == 'f') {
            pos += 4;
        } else if (kind == '?') {
            pos += 1;
        } else {
            PyErr_Format(PyExc_ValueError, "unknown chunk kind %c (not d, f or ?)", kind);
            Py_DECREF(seen);
            return -1;
        }
    }
    self->distinct = PySet_GET_SIZE(seen);
    Py_DECREF(seen);
    self->body = pos;
    self->min_size = min_size;
    if (min_size >= 0) {
        if (min_size < pos || footer_len != 0 || !PyTuple_CheckExact(clip) || PyTuple_GET_SIZE(clip) != n) {
            PyErr_SetString(PyExc_ValueError, "input mode needs min_size >= the chunks' bytes, no "
                                              "footer and a clip tuple with one item per chunk");
            return -1;
        }
        self->lo = PyMem_Malloc((size_t)n * sizeof(double));
        self->hi = PyMem_Malloc((size_t)n * sizeof(double));
        self->clipped = PyMem_Calloc((size_t)n, 1);
        if (self->lo == NULL || self->hi == NULL || self->clipped == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            PyObject *bounds = PyTuple_GET_ITEM(clip, i);
            if (bounds == Py_None) {
                continue;
            }
            if (!PyTuple_CheckExact(bounds) || PyTuple_GET_SIZE(bounds) != 2 ||
                !PyFloat_CheckExact(PyTuple_GET_ITEM(bounds, 0)) ||
                !PyFloat_CheckExact(PyTuple_GET_ITEM(bounds, 1)) || self->kinds[i] == '?') {
                PyErr_Format(PyExc_ValueError, "clip[%zd] is neither None nor (float lo, float hi) "
                                               "of a number chunk", i);
                return -1;
            }
            self->lo[i] = PyFloat_AS_DOUBLE(PyTuple_GET_ITEM(bounds, 0));
            self->hi[i] = PyFloat_AS_DOUBLE(PyTuple_GET_ITEM(bounds, 1));
            self->clipped[i] = 1;
        }
    } else if (clip != Py_None) {
        PyErr_SetString(PyExc_ValueError, "clip needs input mode (min_size)");
        return -1;
    }
    self->le = big_endian ? 0 : 1;
    memcpy(self->footer, footer, (size_t)footer_len);
    self->footer_len = footer_len;
    Py_INCREF(fallback_encode);
    self->fallback_encode = fallback_encode;
    Py_INCREF(fallback_decode);
    self->fallback_decode = fallback_decode;
    return 0;
}

/* 1: *out holds the value; 0: not a type this path takes (fall back); -1: a Python error to raise. */
static int
as_double(PyObject *v, double *out)
{
    if (PyFloat_CheckExact(v)) {
        *out = PyFloat_AS_DOUBLE(v);
        return 1;
    }
    if (PyLong_CheckExact(v) || PyBool_Check(v)) {
        double d = PyLong_AsDouble(v);
        if (d == -1.0 && PyErr_Occurred()) {
            if (!PyErr_ExceptionMatches(PyExc_OverflowError)) {
                return -1;
            }
            PyErr_Clear(); /* the fallback names the overflow */
            return 0;
        }
        *out = d;
        return 1;
    }
    return 0;
}

/* Write chunk i's wire bytes for the number d, as FlightGear writes a property holding d. */
static int
pack_double(RawCodec *self, Py_ssize_t i, double d, unsigned char *at)
{
    if (self->kinds[i] == '?') {
        *at = d != 0.0; /* getBoolValue of a double property: non-zero, NaN included, is true */
        return 0;
    }
    if (self->kinds[i] == 'd') {
        /* FlightGear sends offset + x * factor: 0.0 + x turns -0.0 into +0.0. */
        return PyFloat_Pack8(0.0 + d, (char *)at, self->le);
    }
    /* getFloatValue rounds to float32 (overflow: inf); 0 + f * 1 then clears -0.0. */
    float f = (float)d;
    return PyFloat_Pack4((double)(0.0f + f), (char *)at, self->le);
}

/* Write chunk i's wire bytes for the value v: 1 done, 0 not a value this path takes, -1 error. */
static int
pack_value(RawCodec *self, Py_ssize_t i, PyObject *v, unsigned char *at)
{
    double d;
    if (self->kinds[i] == '?') {
        /* getBoolValue: true, false, or a number that is non-zero (NaN too), as bool(x). */
        if (v == Py_True || v == Py_False) {
            *at = v == Py_True;
        } else if (PyFloat_CheckExact(v)) {
            *at = PyFloat_AS_DOUBLE(v) != 0.0;
        } else if (PyLong_CheckExact(v)) {
            *at = PyObject_IsTrue(v) == 1; /* an exact int: no Python code runs */
        } else {
            return 0;
        }
        return 1;
    }
    int ok = as_double(v, &d);
    if (ok <= 0) {
        return ok;
    }
    return pack_double(self, i, d, at) < 0 ? -1 : 1;
}

/* The record in data, or NULL where decode leaves data to its fallback: output mode takes
 * exactly the record with its footer, input mode anything from min_size on (FlightGear cuts a
 * longer datagram to the record). */
static const unsigned char *
record_of(RawCodec *self, PyObject *data)
{
    if (!PyBytes_CheckExact(data)) {
        return NULL;
    }
    const unsigned char *p = (const unsigned char *)PyBytes_AS_STRING(data);
    if (self->min_size >= 0) {
        return PyBytes_GET_SIZE(data) >= self->min_size ? p : NULL;
    }
    if (PyBytes_GET_SIZE(data) != self->body + self->footer_len) {
        return NULL;
    }
    if (self->footer_len && memcmp(p + self->body, self->footer, (size_t)self->footer_len) != 0) {
        return NULL;
    }
    return p;
}

/* One chunk's value from its wire bytes: a new reference, or NULL with an error set. */
static PyObject *
unpack_value(RawCodec *self, Py_ssize_t i, const unsigned char *p)
{
    const unsigned char *at = p + self->offsets[i];
    double x;
    switch (self->kinds[i]) {
    case 'd':
    case 'f':
        x = self->kinds[i] == 'd' ? PyFloat_Unpack8((const char *)at, self->le)
                                  : PyFloat_Unpack4((const char *)at, self->le);
        if (x == -1.0 && PyErr_Occurred()) {
            return NULL;
        }
        if (self->min_size >= 0) {
            /* FlightGear's input: offset + factor * x (0.0 + x: -0.0 reads +0.0), then
             * SGMisc::clip's ?: comparisons, which let NaN through. */
            x = 0.0 + x;
            if (self->clipped[i]) {
                if (self->hi[i] < x) {
                    x = self->hi[i];
                }
                if (self->lo[i] > x) {
                    x = self->lo[i];
                }
            }
        }
        return PyFloat_FromDouble(x);
    default: /* '?': any non-zero byte reads true, as struct's '?' */
        return Py_NewRef(*at ? Py_True : Py_False);
    }
}

/* A new datagram of the record's size with its footer in place; *p points at its first byte. */
static PyObject *
new_record(RawCodec *self, unsigned char **p)
{
    PyObject *result = PyBytes_FromStringAndSize(NULL, self->body + self->footer_len);
    if (result == NULL) {
        return NULL;
    }
    *p = (unsigned char *)PyBytes_AS_STRING(result);
    if (self->footer_len) {
        memcpy(*p + self->body, self->footer, (size_t)self->footer_len);
    }
    return result;
}

static PyObject *
RawCodec_encode(RawCodec *self, PyObject *values)
{
    /* Input mode writes what FlightGear reads back, which the generated function does. */
    if (self->min_size >= 0 || !PyDict_CheckExact(values) || PyDict_GET_SIZE(values) != self->distinct) {
        goto fallback;
    }
    unsigned char *p;
    PyObject *result = new_record(self, &p);
    if (result == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *v = PyDict_GetItemWithError(values, self->nodes[i]); /* borrowed */
        int ok;
        if (v == NULL) {
            Py_DECREF(result);
            if (PyErr_Occurred()) {
                return NULL;
            }
            goto fallback;
        }
        ok = pack_value(self, i, v, p + self->offsets[i]);
        if (ok <= 0) {
            Py_DECREF(result);
            if (ok < 0) {
                return NULL;
            }
            goto fallback;
        }
    }
    return result;

fallback:
    if (self->fallback_encode == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "RawCodec has been cleared");
        return NULL;
    }
    return PyObject_CallOneArg(self->fallback_encode, values);
}

static PyObject *
RawCodec_encode_sources(RawCodec *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2 || !PyTuple_CheckExact(args[0]) || !PyTuple_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "encode_sources(sources, extras) takes two tuples");
        return NULL;
    }
    if (self->min_size >= 0) {
        PyErr_SetString(PyExc_TypeError, "encode_sources is for output sections");
        return NULL;
    }
    PyObject *sources = args[0], *extras = args[1];
    if (PyTuple_GET_SIZE(sources) != self->n) {
        PyErr_Format(PyExc_ValueError, "%zd sources for %zd chunks", PyTuple_GET_SIZE(sources), self->n);
        return NULL;
    }
    unsigned char *p;
    PyObject *result = new_record(self, &p);
    if (result == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *source = PyTuple_GET_ITEM(sources, i);
        unsigned char *at = p + self->offsets[i];
        if (PyLong_CheckExact(source)) {
            Py_ssize_t k = PyLong_AsSsize_t(source);
            if (k == -1 && PyErr_Occurred()) {
                goto error;
            }
            if (k < 0 || k >= PyTuple_GET_SIZE(extras)) {
                PyErr_Format(PyExc_IndexError, "chunk %zd reads extras[%zd] of %zd", i, k,
                             PyTuple_GET_SIZE(extras));
                goto error;
            }
            int ok = pack_value(self, i, PyTuple_GET_ITEM(extras, k), at);
            if (ok <= 0) {
                if (ok == 0) {
                    PyErr_Format(PyExc_TypeError, "extras[%zd] for chunk %zd is not a float, int or bool", k, i);
                }
                goto error;
            }
            continue;
        }
        if (!PyTuple_CheckExact(source) || PyTuple_GET_SIZE(source) != 2 ||
            !PyFloat_CheckExact(PyTuple_GET_ITEM(source, 1))) {
            PyErr_Format(PyExc_TypeError, "source %zd is neither an int nor (getter, float scale)", i);
            goto error;
        }
        PyObject *got = PyObject_CallNoArgs(PyTuple_GET_ITEM(source, 0));
        if (got == NULL) {
            goto error;
        }
        if (!PyFloat_CheckExact(got)) {
            PyErr_Format(PyExc_TypeError, "the getter of chunk %zd returned %.100s, not a float", i,
                         Py_TYPE(got)->tp_name);
            Py_DECREF(got);
            goto error;
        }
        /* Python's "get() * scale + 0.0": two roundings (setup.py turns FMA contraction off). */
        double d = PyFloat_AS_DOUBLE(got) * PyFloat_AS_DOUBLE(PyTuple_GET_ITEM(source, 1));
        d = d + 0.0;
        Py_DECREF(got);
        if (pack_double(self, i, d, at) < 0) {
            goto error;
        }
    }
    return result;

error:
    Py_DECREF(result);
    return NULL;
}

static PyObject *
RawCodec_decode(RawCodec *self, PyObject *const *args, Py_ssize_t nargs, PyObject *kwnames)
{
    Py_ssize_t nkw = kwnames == NULL ? 0 : PyTuple_GET_SIZE(kwnames);
    if (nargs + nkw < 1 || nargs + nkw > 2 || nargs < 1 ||
        (nkw == 1 && PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(kwnames, 0), "current") != 0)) {
        /* Let the Python function word the TypeError for a wrong call. */
        goto fallback;
    }
    const unsigned char *p = record_of(self, args[0]);
    if (p == NULL) {
        goto fallback;
    }
    /* Sized for every key at once: no table growth while it is filled. */
    PyObject *result = NEW_DICT(self->distinct);
    if (result == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *v = unpack_value(self, i, p);
        if (v == NULL || PyDict_SetItem(result, self->nodes[i], v) < 0) {
            Py_XDECREF(v);
            Py_DECREF(result);
            return NULL;
        }
        Py_DECREF(v);
    }
    return result;

fallback:
    if (self->fallback_decode == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "RawCodec has been cleared");
        return NULL;
    }
    return PyObject_Vectorcall(self->fallback_decode, args, (size_t)nargs, kwnames);
}

static PyObject *
RawCodec_decode_tuple(RawCodec *self, PyObject *data)
{
    const unsigned char *p = record_of(self, data);
    if (p == NULL) {
        Py_RETURN_NONE;
    }
    PyObject *result = PyTuple_New(self->n);
    if (result == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *v = unpack_value(self, i, p);
        if (v == NULL) {
            Py_DECREF(result);
            return NULL;
        }
        PyTuple_SET_ITEM(result, i, v);
    }
    return result;
}

static PyObject *
RawCodec_get_size(RawCodec *self, void *closure)
{
    return PyLong_FromSsize_t(self->body + self->footer_len);
}

static PyMethodDef RawCodec_methods[] = {
    {"encode", (PyCFunction)RawCodec_encode, METH_O,
     "encode(values) -> bytes: the datagram FlightGear sends for these property values."},
    {"encode_sources", (PyCFunction)(void (*)(void))RawCodec_encode_sources, METH_FASTCALL,
     "encode_sources(sources, extras) -> bytes: encode() of the values the sources give."},
    {"decode", (PyCFunction)(void (*)(void))RawCodec_decode, METH_FASTCALL | METH_KEYWORDS,
     "decode(data, current=None) -> dict: the property values a receiver recovers."},
    {"decode_tuple", (PyCFunction)RawCodec_decode_tuple, METH_O,
     "decode_tuple(data) -> tuple | None: decode's values in chunk order; None where decode "
     "would fall back."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef RawCodec_getset[] = {
    {"size", (getter)RawCodec_get_size, NULL, "datagram bytes, footer included", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject RawCodecType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "protocol.generic._rawcodec.RawCodec",
    .tp_doc = "Encode/decode of a raw binary output section (see the module source's header).",
    .tp_basicsize = sizeof(RawCodec),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)RawCodec_init,
    .tp_traverse = (traverseproc)RawCodec_traverse,
    .tp_clear = (inquiry)RawCodec_clear,
    .tp_dealloc = (destructor)RawCodec_dealloc,
    .tp_methods = RawCodec_methods,
    .tp_getset = RawCodec_getset,
};

static struct PyModuleDef rawcodec_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "protocol.generic._rawcodec",
    .m_doc = "C encode/decode for raw binary output sections of FlightGear's generic protocol.",
    .m_size = -1,
};

PyMODINIT_FUNC
PyInit__rawcodec(void)
{
    if (PyType_Ready(&RawCodecType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&rawcodec_module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&RawCodecType);
    if (PyModule_AddObject(m, "RawCodec", (PyObject *)&RawCodecType) < 0) {
        Py_DECREF(&RawCodecType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
