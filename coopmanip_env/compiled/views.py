"""Scratch views for the allocation-free kernels: the one place that builds unchecked views.

In compiled code, for C-contiguous arrays, :func:`matrix_view`, :func:`vector_view` and
:func:`row_view` build the view directly (data pointer, shape, strides) and give it no reference
of its own (no meminfo). Why: numba's ``reshape`` normalises the shape through a helper at run
time, and every slice or row view is reference counted (an out-of-line NRT_incref / NRT_decref
pair); a control step makes ~50 such views per agent, and these two costs were a third of the
controllers' time (the views are worth 2-6x there).

The contract: the range is **not checked** in the fast mode, and the view must not outlive its
array (a scratch view inside one kernel call, never returned to Python nor stored). Offsets and
sizes come from the declared layouts of :mod:`coopmanip_env.compiled.layout` (use
:func:`block_matrix` / :func:`block_vector` with a :class:`~coopmanip_env.compiled.layout.Block`),
never from hand-counted literals.

Checked mode: with ``COOPMANIP_CHECKED_VIEWS=1`` in the environment at import, every view
checks its range and raises IndexError when it would leave its array (compiled code keeps the
same results otherwise; its cache is kept apart). Plain Python (``NUMBA_DISABLE_JIT=1``) always
checks. The test suite runs the kernels' unit tests in both modes.
"""

from __future__ import annotations

import numpy as np

from coopmanip_env.compiled.jit import CHECKED_VIEWS as CHECKED

__all__ = ["CHECKED", "matrix_view", "vector_view", "row_view", "block_matrix", "block_vector"]


def _range_error(what: str, offset: int, size: int, length: int) -> IndexError:
    return IndexError(f"{what}: [{offset}, {offset + size}) does not fit an array of length {length}")


def matrix_view(a: np.ndarray, offset: int, rows: int, cols: int) -> np.ndarray:
    """The (rows, cols) row-major view of ``a[offset : offset + rows * cols]`` of a 1-D array."""
    if offset < 0 or rows < 0 or cols < 0 or offset + rows * cols > a.shape[0]:
        raise _range_error("matrix_view", offset, rows * cols, a.shape[0])
    return a[offset : offset + rows * cols].reshape((rows, cols))


def vector_view(a: np.ndarray, offset: int, n: int) -> np.ndarray:
    """``a[offset : offset + n]`` of a 1-D array."""
    if offset < 0 or n < 0 or offset + n > a.shape[0]:
        raise _range_error("vector_view", offset, n, a.shape[0])
    return a[offset : offset + n]


def row_view(A: np.ndarray, i: int) -> np.ndarray:
    """Row ``A[i]`` (1-D) of a 2-D array, ``0 <= i < A.shape[0]``."""
    if i < 0 or i >= A.shape[0]:
        raise IndexError(f"row_view: row {i} of an array with {A.shape[0]} rows")
    return A[i]


def block_matrix(a: np.ndarray, blk: tuple) -> np.ndarray:
    """:func:`matrix_view` of a declared block (``blk.offset``, ``blk.rows``, ``blk.cols``)."""
    return matrix_view(a, blk[0], blk[2], blk[3])


def block_vector(a: np.ndarray, blk: tuple) -> np.ndarray:
    """:func:`vector_view` of a declared block (``blk.offset``, ``blk.size``)."""
    return vector_view(a, blk[0], blk[1])


def _register_views() -> None:
    from numba.core import cgutils, types
    from numba.extending import intrinsic, overload

    try:
        from numba.np.arrayobj import make_array, populate_array
    except ImportError:  # a numba that moved these internals: ordinary slicing (same results, slower)
        make_array = populate_array = None

    def _c_array(a, ndim):
        return make_array is not None and isinstance(a, types.Array) and a.ndim == ndim and a.layout == "C"

    def _build(context, builder, aryty, ary_val, retty, off, shape, inner):
        ary = make_array(aryty)(context, builder, ary_val)
        view = make_array(retty)(context, builder)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(aryty.dtype)))
        strides = [itemsize] if len(shape) == 1 else [builder.mul(inner, itemsize), itemsize]
        populate_array(view, data=builder.gep(ary.data, [off], inbounds=True), shape=cgutils.pack_array(builder, shape),
                       strides=cgutils.pack_array(builder, strides), itemsize=itemsize, meminfo=None, parent=None)
        return view._getvalue()

    @intrinsic
    def _matrix(typingctx, a, offset, rows, cols):
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 2, "C")

        def codegen(context, builder, sig, args):
            off, nr, nc = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:], strict=True))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nr, nc], nc)

        return retty(a, offset, rows, cols), codegen

    @intrinsic
    def _vector(typingctx, a, offset, n):
        if not _c_array(a, 1):
            return None
        retty = types.Array(a.dtype, 1, "C")

        def codegen(context, builder, sig, args):
            off, nn = (context.cast(builder, v, t, types.intp) for v, t in zip(args[1:], sig.args[1:], strict=True))
            return _build(context, builder, sig.args[0], args[0], retty, off, [nn], None)

        return retty(a, offset, n), codegen

    @intrinsic
    def _row(typingctx, A, i):
        if not _c_array(A, 2):
            return None
        retty = types.Array(A.dtype, 1, "C")

        def codegen(context, builder, sig, args):
            ary = make_array(sig.args[0])(context, builder, args[0])
            ncols = cgutils.unpack_tuple(builder, ary.shape, 2)[1]
            ii = context.cast(builder, args[1], sig.args[1], types.intp)
            return _build(context, builder, sig.args[0], args[0], retty, builder.mul(ii, ncols), [ncols], None)

        return retty(A, i), codegen

    if CHECKED:  # ordinary (reference-counted) slicing after a range check
        @overload(matrix_view, inline="always")
        def _matrix_view_checked(a, offset, rows, cols):
            def impl(a, offset, rows, cols):
                if offset < 0 or rows < 0 or cols < 0 or offset + rows * cols > a.shape[0]:
                    raise IndexError("matrix_view: block out of range")
                return a[offset : offset + rows * cols].reshape((rows, cols))
            return impl

        @overload(vector_view, inline="always")
        def _vector_view_checked(a, offset, n):
            def impl(a, offset, n):
                if offset < 0 or n < 0 or offset + n > a.shape[0]:
                    raise IndexError("vector_view: block out of range")
                return a[offset : offset + n]
            return impl

        @overload(row_view, inline="always")
        def _row_view_checked(A, i):
            def impl(A, i):
                if i < 0 or i >= A.shape[0]:
                    raise IndexError("row_view: row out of range")
                return A[i]
            return impl
    else:
        @overload(matrix_view, inline="always")
        def _matrix_view_ol(a, offset, rows, cols):
            if _c_array(a, 1):
                return lambda a, offset, rows, cols: _matrix(a, offset, rows, cols)
            return lambda a, offset, rows, cols: a[offset : offset + rows * cols].reshape((rows, cols))

        @overload(vector_view, inline="always")
        def _vector_view_ol(a, offset, n):
            if _c_array(a, 1):
                return lambda a, offset, n: _vector(a, offset, n)
            return lambda a, offset, n: a[offset : offset + n]

        @overload(row_view, inline="always")
        def _row_view_ol(A, i):
            if _c_array(A, 2):
                return lambda A, i: _row(A, i)
            return lambda A, i: A[i]

    @overload(block_matrix, inline="always")
    def _block_matrix_ol(a, blk):
        return lambda a, blk: matrix_view(a, blk[0], blk[2], blk[3])

    @overload(block_vector, inline="always")
    def _block_vector_ol(a, blk):
        return lambda a, blk: vector_view(a, blk[0], blk[1])


_register_views()
