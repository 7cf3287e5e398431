/* protocol._slotpack: read a slotted dataclass's fields straight into struct.pack's arguments.
 *
 * StructTable.compile_encoder's generated encoder calls ``pack(m.a, *m.b, ...)``: for FGNetFDM's 58
 * fields (15 of them tuples) the argument list costs as much as the packing. SlotPacker builds
 * the same argument vector in C from the slots' offsets and calls ``pack`` once.
 *
 * SlotPacker(cls, fields, pack, error)
 *   cls     the slotted class; instances of exactly this class are taken
 *   fields  tuple of (name, n, const): name None -> the constant object ``const``; n == 0 -> the
 *           slot ``name``; n > 0 -> the slot ``name`` holding a tuple of exactly n items
 *   pack    the struct.Struct.pack to call
 *   error   the exception class raised for anything not taken (another class, an unset slot, a
 *           tuple of another length), which the generated encoder answers with its checked path
 *
 * packer.pack(obj) -> pack(*flattened fields). Each slot's object is held for the duration of the call
 * (the arguments are its items), so nothing pack runs can free them under it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#define SMALL 256

typedef struct {
    PyObject_HEAD
    PyTypeObject *cls;
    Py_ssize_t nfields;
    Py_ssize_t *offsets;  /* -1 for a constant */
    Py_ssize_t *counts;   /* 0 scalar, n > 0 tuple of n */
    PyObject **consts;    /* strong references, NULL for slots */
    Py_ssize_t nargs;     /* flattened argument count */
    PyObject *pack;
    PyObject *error;
} SlotPacker;

static void
SlotPacker_dealloc(SlotPacker *self)
{
    if (self->consts != NULL) {
        for (Py_ssize_t i = 0; i < self->nfields; i++) {
            Py_XDECREF(self->consts[i]);
        }
        PyMem_Free(self->consts);
    }
    PyMem_Free(self->offsets);
    PyMem_Free(self->counts);
    Py_XDECREF(self->cls);
    Py_XDECREF(self->pack);
    Py_XDECREF(self->error);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int
SlotPacker_init(SlotPacker *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"cls", "fields", "pack", "error", NULL};
    PyObject *cls, *fields, *pack, *error;
    if (self->offsets != NULL) {
        PyErr_SetString(PyExc_TypeError, "SlotPacker is initialised once");
        return -1;
    }
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!O!OO", kwlist, &PyType_Type, &cls, &PyTuple_Type,
                                     &fields, &pack, &error)) {
        return -1;
    }
    if (!PyCallable_Check(pack) || !PyExceptionClass_Check(error)) {
        PyErr_SetString(PyExc_TypeError, "pack must be callable and error an exception class");
        return -1;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(fields);
    self->offsets = PyMem_Malloc((size_t)(n ? n : 1) * sizeof(Py_ssize_t));
    self->counts = PyMem_Malloc((size_t)(n ? n : 1) * sizeof(Py_ssize_t));
    self->consts = PyMem_Calloc((size_t)(n ? n : 1), sizeof(PyObject *));
    if (self->offsets == NULL || self->counts == NULL || self->consts == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    self->nfields = n;
    Py_ssize_t total = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *item = PyTuple_GET_ITEM(fields, i);
        PyObject *name, *cst;
        Py_ssize_t count;
        if (!PyTuple_Check(item) || !PyArg_ParseTuple(item, "OnO;fields are (name, n, const)", &name,
                                                       &count, &cst)) {
            if (!PyErr_Occurred()) {
                PyErr_SetString(PyExc_TypeError, "fields are (name, n, const) tuples");
            }
            return -1;
        }
        if (count < 0) {
            PyErr_SetString(PyExc_ValueError, "a field's n must be >= 0");
            return -1;
        }
        self->counts[i] = count;
        if (name == Py_None) {
            if (count != 0) {
                PyErr_SetString(PyExc_ValueError, "a constant field is a scalar (n == 0)");
                return -1;
            }
            Py_INCREF(cst);
            self->consts[i] = cst;
            self->offsets[i] = -1;
            total += 1;
            continue;
        }
        PyObject *descr = PyObject_GetAttr(cls, name);
        if (descr == NULL) {
            return -1;
        }
        if (!Py_IS_TYPE(descr, &PyMemberDescr_Type)) {
            PyErr_Format(PyExc_TypeError, "%R is not a slot of %R", name, cls);
            Py_DECREF(descr);
            return -1;
        }
        PyMemberDef *member = ((PyMemberDescrObject *)descr)->d_member;
        if (member->type != T_OBJECT_EX) {
            PyErr_Format(PyExc_TypeError, "slot %R of %R is not an object slot", name, cls);
            Py_DECREF(descr);
            return -1;
        }
        self->offsets[i] = member->offset;
        Py_DECREF(descr);
        total += count ? count : 1;
    }
    self->nargs = total;
    Py_INCREF(cls);
    self->cls = (PyTypeObject *)cls;
    Py_INCREF(pack);
    self->pack = pack;
    Py_INCREF(error);
    self->error = error;
    return 0;
}

static PyObject *
SlotPacker_pack(SlotPacker *self, PyObject *obj)
{
    if (self->cls == NULL) {
        PyErr_SetString(PyExc_TypeError, "SlotPacker not initialised");
        return NULL;
    }
    if (Py_TYPE(obj) != self->cls) {
        PyErr_Format(self->error, "SlotPacker takes %s, not %s", self->cls->tp_name, Py_TYPE(obj)->tp_name);
        return NULL;
    }
    PyObject *small_args[SMALL], *small_held[SMALL];
    PyObject **argv = small_args, **held = small_held;
    if (self->nargs > SMALL || self->nfields > SMALL) {
        argv = PyMem_Malloc((size_t)self->nargs * sizeof(PyObject *));
        held = PyMem_Malloc((size_t)self->nfields * sizeof(PyObject *));
        if (argv == NULL || held == NULL) {
            PyMem_Free(argv == small_args ? NULL : argv);
            PyMem_Free(held == small_held ? NULL : held);
            return PyErr_NoMemory();
        }
    }
    Py_ssize_t k = 0, nheld = 0;
    PyObject *result = NULL;
    for (Py_ssize_t i = 0; i < self->nfields; i++) {
        PyObject *v = self->offsets[i] < 0 ? self->consts[i]
                                           : *(PyObject **)((char *)obj + self->offsets[i]);
        Py_ssize_t count = self->counts[i];
        if (v == NULL) {
            PyErr_SetString(self->error, "a field of the instance is not set");
            goto done;
        }
        if (count == 0) {
            argv[k++] = v;
        } else {
            if (!PyTuple_CheckExact(v) || PyTuple_GET_SIZE(v) != count) {
                PyErr_Format(self->error, "an array field holds %R, not a tuple of %zd", v, count);
                goto done;
            }
            for (Py_ssize_t j = 0; j < count; j++) {
                argv[k++] = PyTuple_GET_ITEM(v, j);
            }
        }
        Py_INCREF(v);
        held[nheld++] = v;
    }
    result = PyObject_Vectorcall(self->pack, argv, (size_t)k, NULL);
done:
    for (Py_ssize_t i = 0; i < nheld; i++) {
        Py_DECREF(held[i]);
    }
    if (argv != small_args) {
        PyMem_Free(argv);
        PyMem_Free(held);
    }
    return result;
}

static PyMethodDef SlotPacker_methods[] = {
    {"pack", (PyCFunction)SlotPacker_pack, METH_O, "pack(obj) -> bytes: pack(*obj's fields, flattened)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject SlotPackerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "protocol._slotpack.SlotPacker",
    .tp_doc = "pack(*fields of a slotted instance), the argument vector built in C (see the source).",
    .tp_basicsize = sizeof(SlotPacker),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)SlotPacker_init,
    .tp_dealloc = (destructor)SlotPacker_dealloc,
    .tp_methods = SlotPacker_methods,
};

static struct PyModuleDef slotpack_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "protocol._slotpack",
    .m_doc = "Build struct.pack's arguments from a slotted instance's fields in C.",
    .m_size = -1,
};

PyMODINIT_FUNC
PyInit__slotpack(void)
{
    if (PyType_Ready(&SlotPackerType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&slotpack_module);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&SlotPackerType);
    if (PyModule_AddObject(m, "SlotPacker", (PyObject *)&SlotPackerType) < 0) {
        Py_DECREF(&SlotPackerType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
