"""Array views without reference counts, for the hot loops of compiled code.

numba keeps every array alive by counting references to it, with atomic instructions, each time
an array is bound to a name: a view ``q[i]``, an argument of an inlined function. In a loop that
passes many arrays to small inlined functions, as the engine's step does, that counting can
cost more than the work. :func:`unowned` gives views of arrays that own nothing, whose counting
is a test for null; whoever holds the owners keeps them alive with :func:`keep_alive` after the
last use of the views::

    owners = (np.zeros(n), np.empty(m))
    values, scratch = unowned(owners)
    ...                       # the loop, on values and scratch only
    keep_alive(owners)

An unowned view must not outlive its owner: never return one or store it beyond the function
that holds the owner.

Two more helpers of the same low level: :func:`flat`, a one-dimensional view of a C-contiguous
array without numba's reshape check, and :func:`prefetch`, a hint that a row will be read soon.
"""

from __future__ import annotations

import numba
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic


@intrinsic
def unowned(typingctx, arrays):
    """The arrays of the tuple ``arrays`` as views that own nothing: the same data, shapes and
    strides, with no reference count.

    numba counts references to every array it binds to a name, and an inlined function binds
    each array it takes at every call: with the ~20 arrays a robot-step passes, those atomic
    increments and decrements would take most of the step's time (docs/performance.md).
    Counting a view that owns nothing costs a test for null. The caller keeps the owners alive
    for as long as the views are used (see :func:`keep_alive`).
    """
    if not isinstance(arrays, types.BaseTuple) or not all(
        isinstance(t, types.Array) for t in arrays.types
    ):
        return None

    def codegen(context, builder, signature, args):
        (tuple_value,) = args
        out = cgutils.get_null_value(context.get_value_type(signature.return_type))
        for k, array_type in enumerate(signature.args[0].types):
            array = context.make_array(array_type)(
                context, builder, value=builder.extract_value(tuple_value, k)
            )
            array.meminfo = cgutils.get_null_value(array.meminfo.type)
            array.parent = cgutils.get_null_value(array.parent.type)
            out = builder.insert_value(out, array._getvalue(), k)
        return out

    return arrays(arrays), codegen


@numba.njit(cache=True)
def keep_alive(owners):
    """Nothing; a use of ``owners`` after the last use of their :func:`unowned` views, so that
    numba does not free them earlier (it frees an array after its name's last use)."""
    return len(owners)


@intrinsic
def flat(typingctx, array):
    """The C-contiguous ``array`` as a one-dimensional view of the same data, in C order.

    ``array.reshape(-1)`` is the same view, but numba's reshape calls a C helper to check that
    no copy is needed, which costs more than the loop it serves in the TD update; a C-contiguous
    array needs no check. Like any view, it counts a reference to its owner (nothing for an
    :func:`unowned` view).
    """
    if not isinstance(array, types.Array) or array.layout != "C":
        return None
    result = array.copy(ndim=1, layout="C")

    def codegen(context, builder, signature, args):
        (value,) = args
        source = context.make_array(array)(context, builder, value=value)
        size = cgutils.intp_t(1)
        for extent in cgutils.unpack_tuple(builder, source.shape):
            size = builder.mul(size, extent)
        out = context.make_array(result)(context, builder)
        context.populate_array(
            out,
            data=source.data,
            shape=[size],
            strides=[source.itemsize],
            itemsize=source.itemsize,
            meminfo=source.meminfo,
            parent=source.parent,
        )
        return impl_ret_borrowed(context, builder, result, out._getvalue())

    return result(array), codegen


#: ``llvm.prefetch``'s first argument after the address: a read (0) or a write (1).
READ, WRITE = 0, 1


def _hint(context, builder, array, ary, indices, access):
    """Emit ``llvm.prefetch`` of the address of ``ary[indices]`` (``ary``: the array structure of
    numba type ``array``) for ``access``, kept in every cache level (3), of data (1)."""
    int32 = ir.IntType(32)
    fnty = ir.FunctionType(ir.VoidType(), [cgutils.voidptr_t, int32, int32, int32])
    fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
    pointer = cgutils.get_item_pointer2(
        context,
        builder,
        ary.data,
        cgutils.unpack_tuple(builder, ary.shape),
        cgutils.unpack_tuple(builder, ary.strides),
        array.layout,
        indices,
    )
    builder.call(
        fn, [builder.bitcast(pointer, cgutils.voidptr_t), int32(access), int32(3), int32(1)]
    )


@intrinsic
def prefetch(typingctx, array, row):
    """A hint to the processor that ``array[row]`` (a row of a C-contiguous 2-D array) will be
    read soon: ``llvm.prefetch`` of its first and last elements, so that a row across two cache
    lines is fetched whole. It reads and changes nothing, and cannot fault: ``row`` is not
    checked, and a row outside the array only wastes the hint."""
    if not (isinstance(array, types.Array) and array.ndim == 2 and array.layout == "C"):
        return None
    if not isinstance(row, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        array_value, row_value = args
        ary = context.make_array(array)(context, builder, value=array_value)
        row_value = context.cast(builder, row_value, signature.args[1], types.intp)
        last = builder.sub(cgutils.unpack_tuple(builder, ary.shape)[1], cgutils.intp_t(1))
        for column in (cgutils.intp_t(0), last):
            _hint(context, builder, array, ary, [row_value, column], READ)
        return context.get_dummy_value()

    return types.none(array, row), codegen


@intrinsic
def prefetch_entry(typingctx, array, index):
    """A hint to the processor that ``array[index]`` (an entry of a C-contiguous 1-D array) will
    be written soon: ``llvm.prefetch`` of its address for a write. Like :func:`prefetch` it reads
    and changes nothing, and cannot fault: ``index`` is not checked."""
    if not (isinstance(array, types.Array) and array.ndim == 1 and array.layout == "C"):
        return None
    if not isinstance(index, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        array_value, index_value = args
        ary = context.make_array(array)(context, builder, value=array_value)
        index_value = context.cast(builder, index_value, signature.args[1], types.intp)
        _hint(context, builder, array, ary, [index_value], WRITE)
        return context.get_dummy_value()

    return types.none(array, index), codegen
