"""Scratch views for the allocation-free kernels (the one place that builds unchecked views).

See :func:`matrix_view` for the contract. Offsets come from the layouts of
:mod:`coopmanip_env.compiled.layout`, never from hand-counted literals.
"""

from __future__ import annotations

import numpy as np


# ----------------------------------------------------------------------------------------
# Scratch views for the allocation-free kernels
# ----------------------------------------------------------------------------------------
# In compiled code, for C-contiguous arrays, these build the view directly (data pointer,
# shape, strides) and give it no reference of its own (no meminfo). Why: numba's ``reshape``
# normalises the shape through a helper at run time, and every slice or row view is reference
# counted (an out-of-line NRT_incref / NRT_decref pair); a control step makes ~50 such views per
# agent, and these two costs were a third of the controller's time. The price is the contract:
# the range is **not checked** (the caller guarantees it; the kernels' scratch sizes are
# constants checked once by their entry points), and the view must not outlive its array (a
# scratch view inside one kernel call; never returned to Python nor stored). Other layouts, and
# plain Python (``NUMBA_DISABLE_JIT=1``), use ordinary slicing, with the same result.
def matrix_view(a: np.ndarray, offset: int, rows: int, cols: int) -> np.ndarray:
    """The (rows, cols) row-major view of ``a[offset : offset + rows * cols]`` (a 1-D array):
    ``a[offset : offset + rows * cols].reshape((rows, cols))`` (see the note above)."""
    return a[offset : offset + rows * cols].reshape((rows, cols))


def vector_view(a: np.ndarray, offset: int, n: int) -> np.ndarray:
    """``a[offset : offset + n]`` of a 1-D array (see the note above)."""
    return a[offset : offset + n]


def row_view(A: np.ndarray, i: int) -> np.ndarray:
    """Row ``A[i]`` (1-D) of a 2-D array, ``0 <= i < A.shape[0]`` (see the note above)."""
    return A[i]


def _register_views() -> None:
    from numba.core import cgutils, types
    from numba.extending import intrinsic, overload

    try:
        from numba.np.arrayobj import make_array, populate_array
    except ImportError:  # a numba that moved these internals: ordinary slicing (same results, slower)
        make_array = populate_array = None

    def _c_array(a, ndim):  # noqa: ANN001, ANN202
        return make_array is not None and isinstance(a, types.Array) and a.ndim == ndim and a.layout == "C"

    def _build(context, builder, aryty, ary_val, retty, off, shape, inner):  # noqa: ANN001, ANN202
        ary = make_array(aryty)(context, builder, ary_val)
        view = make_array(retty)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(aryty.dtype)))
        strides = [itemsize] if len(shape) == 1 else [builder.mul(inner, itemsize), itemsize]
        populate_array(view, data=builder.gep(ary.data, [off], inbounds=True), shape=cgutils.pack_array(builder, shape),
                       strides=cgutils.pack_array(builder, strides), itemsize=itemsize, meminfo=None, parent=None)
        return view._getvalue()

    @intrinsic
    def _matrix(typingctx, a, offset, rows, cols):  # noqa: ANN001, ARG001
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 2, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            off, nr, nc = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:]))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nr, nc], nc)

        return retty(a, offset, rows, cols), codegen

    @intrinsic
    def _vector(typingctx, a, offset, n):  # noqa: ANN001, ARG001
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 1, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            off, nn = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:]))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nn], None)

        return retty(a, offset, n), codegen

    @intrinsic
    def _row(typingctx, A, i):  # noqa: ANN001, ARG001
        if not _c_array(A, 2):
            return None
        retty = types.Array(A.dtype, 1, "C")

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            ary = make_array(sig.args[0])(context, builder, args[0])
            ncols = cgutils.unpack_tuple(builder, ary.shape, 2)[1]
            ii = context.cast(builder, args[1], sig.args[1], types.intp)
            return _build(context, builder, sig.args[0], args[0], retty, builder.mul(ii, ncols), [ncols], None)

        return retty(A, i), codegen

    @overload(matrix_view, inline="always")
    def _matrix_view_ol(a, offset, rows, cols):  # noqa: ANN001, ANN202, ARG001
        if _c_array(a, 1):
            return lambda a, offset, rows, cols: _matrix(a, offset, rows, cols)
        return lambda a, offset, rows, cols: a[offset : offset + rows * cols].reshape((rows, cols))

    @overload(vector_view, inline="always")
    def _vector_view_ol(a, offset, n):  # noqa: ANN001, ANN202, ARG001
        if _c_array(a, 1):
            return lambda a, offset, n: _vector(a, offset, n)
        return lambda a, offset, n: a[offset : offset + n]

    @overload(row_view, inline="always")
    def _row_view_ol(A, i):  # noqa: ANN001, ANN202, ARG001
        if _c_array(A, 2):
            return lambda A, i: _row(A, i)
        return lambda A, i: A[i]


_register_views()
