"""MuJoCo's C functions and mjData's fields for compiled code (numba), so that a simulation's
loop, its controller included, runs without a Python call per step (mjtraj.sim.stepping).

- The functions (``FUNCTIONS``) are called by address through ``call``: numba's own ctypes calls
  embed the address in the code, which then cannot be cached, and would compile anew in every
  process. ``functions()`` gives their addresses, in libmujoco as the ``mujoco`` package loaded it.
- mjData's arrays of fixed size (qpos, qvel, xpos, ...) are passed as the numpy views the
  bindings give, which are mjData's own memory. Those the arena holds (the contacts, efc_*) move
  from step to step; their pointers and the counts (ncon) are read from the mjData struct at the
  offsets of ``Layout``, laid out with ctypes from the declarations ``mujoco.introspect`` ships
  with the installed MuJoCo, and checked against the bindings' own values on every new model.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from llvmlite import ir
from mujoco.introspect import ast_nodes, structs
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

# the functions the compiled loop calls, in the order of the address array ``functions()``
FUNCTIONS = (
    "mj_step1",
    "mj_step2",
    "mj_fullM",
    "mj_jacSite",
    "mj_jacBody",
    "mj_jacDot",
    "mj_differentiatePos",
    "mju_subQuat",
)
STEP1, STEP2, FULL_M, JAC_SITE, JAC_BODY, JAC_DOT, DIFFERENTIATE_POS, SUB_QUAT = range(len(FUNCTIONS))

_SCALARS = {
    "int": ctypes.c_int,
    "mjtNum": ctypes.c_double,
    "mjtSize": ctypes.c_int64,
    "size_t": ctypes.c_size_t,
    "uint64_t": ctypes.c_uint64,
    "uintptr_t": ctypes.c_size_t,
    "mjtBool": ctypes.c_bool,
    "mjtByte": ctypes.c_ubyte,
}


def _ctype(declared):
    if isinstance(declared, ast_nodes.PointerType):
        return ctypes.c_void_p
    if isinstance(declared, ast_nodes.ArrayType):
        element = _ctype(declared.inner_type)
        for extent in reversed(declared.extents):
            element = element * extent
        return element
    if declared.name in _SCALARS:
        return _SCALARS[declared.name]
    return _struct(declared.name)


@functools.cache
def _struct(name: str):
    """The ctypes Structure of a MuJoCo struct, from its declaration in mujoco.introspect."""
    fields = [(f.name, _ctype(f.type)) for f in structs.STRUCTS[name].fields]
    return type(name, (ctypes.Structure,), {"_fields_": fields})


@dataclass(frozen=True)
class Layout:
    """Byte offsets in mjData of what the compiled loop reads there, and of a contact's fields in
    mjContact (``size`` bytes each)."""

    ncon: int
    contact: int
    efc_aref: int
    efc_force: int
    size: int
    pos: int
    frame: int
    geom: int
    efc_address: int

    @classmethod
    @functools.cache
    def of_installed(cls) -> Layout:
        data, contact = _struct("mjData"), _struct("mjContact")
        return cls(
            data.ncon.offset,
            data.contact.offset,
            data.efc_aref.offset,
            data.efc_force.offset,
            ctypes.sizeof(contact),
            contact.pos.offset,
            contact.frame.offset,
            contact.geom.offset,
            contact.efc_address.offset,
        )

    def check(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """Raise where the offsets do not read what the bindings read (a MuJoCo whose struct does
        not match its introspection), comparing addresses only, nothing dereferenced: ncon, the
        pointers of qpos, efc_aref, efc_force and of the contacts, and the contacts' stride and
        fields (the bindings' contact arrays are strided views of mjContact)."""
        at = d._address
        fine = _read_pointer(at + _struct("mjData").qpos.offset) == d.qpos.ctypes.data
        fine = fine and _read_int(at + self.ncon) == d.ncon
        if fine and d.ncon:
            contact = d.contact
            base = _read_pointer(at + self.contact)
            fine = (
                contact.pos.strides[0] == self.size
                and all(
                    getattr(contact, name).ctypes.data - base == getattr(self, name)
                    for name in ("pos", "frame", "geom", "efc_address")
                )
                and _read_pointer(at + self.efc_aref) == d.efc_aref.ctypes.data
                and _read_pointer(at + self.efc_force) == d.efc_force.ctypes.data
            )
        if not fine:
            raise RuntimeError(f"MuJoCo {mujoco.__version__}: mjData's layout differs from mujoco.introspect's")


def _read_int(address: int) -> int:
    return ctypes.c_int.from_address(address).value


def _read_pointer(address: int) -> int:
    return ctypes.c_void_p.from_address(address).value or 0


@functools.cache
def functions() -> np.ndarray:
    """The addresses of FUNCTIONS in the libmujoco the bindings loaded (int64, for ``call``)."""
    folder = os.path.dirname(mujoco.__file__)
    names = sorted(
        glob.glob(os.path.join(folder, "libmujoco.so*")) + glob.glob(os.path.join(folder, "libmujoco*.dylib"))
    )
    names += glob.glob(os.path.join(folder, "mujoco.dll"))
    if not names:
        raise RuntimeError(f"no libmujoco beside {mujoco.__file__}")
    lib = ctypes.CDLL(names[0])
    return np.array([ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in FUNCTIONS], dtype=np.int64)


@intrinsic
def pointer(typingctx, address):
    """An integer address as a C pointer (void*)."""

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


@intrinsic
def call(typingctx, address, arguments):
    """Call the C function at ``address`` (void return) with the tuple ``arguments``: pointers
    (``pointer``), int32 for C int, float64 for double."""

    def codegen(context, builder, signature, args):
        function, packed = args
        values = [builder.extract_value(packed, i) for i in range(len(arguments.types))]
        prototype = ir.FunctionType(ir.VoidType(), [v.type for v in values])
        builder.call(builder.inttoptr(function, prototype.as_pointer()), values)
        return context.get_dummy_value()

    return types.none(address, arguments), codegen


@njit(cache=True, inline="always")
def address(array) -> int:
    return array.ctypes.data


@njit(cache=True, inline="always")
def ints(at: int, count: int):
    """``count`` C ints at address ``at``, as an array (a view)."""
    return carray(pointer(at), (count,), np.int32)


@njit(cache=True, inline="always")
def doubles(at: int, count: int):
    """``count`` doubles at address ``at``, as an array (a view)."""
    return carray(pointer(at), (count,), np.float64)


@njit(cache=True, inline="always")
def read_pointer(at: int) -> int:
    return carray(pointer(at), (1,), np.int64)[0]
