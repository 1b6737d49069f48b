"""Declared layouts of the packed float64 vectors that compiled kernels share.

Every packed vector of the compiled layer (a plant's constant parameters, a controller's state
row, gains, scratch) is declared once here or next to its kernel as a :class:`Layout`: named
blocks laid one after another, whose offsets are *computed*. Kernels read the offsets by name
(``P_DT = PLANT_PARAMS["dt"].offset``, or a :class:`Block` itself, a named tuple of ints that
numba freezes as a constant), so no offset is ever counted by hand, blocks cannot overlap, and
the total size follows from the declaration.

A layout may have a part repeated once per agent (``per_agent=...``): then ``size(n)`` is
``fixed_size + n * agent_size`` and agent i's block ``b`` starts at
``agent_offset(i, b)``.

Example::

    WORK = Layout("observer scratch", [("C", (6, 6)), ("B", (6, 7)), ("rhs", 6)])
    C = WORK["C"]          # Block(offset=0, size=36, rows=6, cols=6)
    # in a kernel: matrix_view(work, C.offset, C.rows, C.cols) or block_matrix(work, C)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import NamedTuple, cast

import numpy as np

__all__ = ["Block", "Layout", "Shape"]

#: A block's shape: n (a vector) or (rows, cols) (a row-major matrix).
Shape = int | Sequence[int]


class Block(NamedTuple):
    """Where one named block sits in a packed vector: ``vector[offset : offset + size]``.

    ``rows``/``cols``: its matrix shape (a vector of n entries is ``rows = n, cols = 1``).
    All fields are ints, so a global ``Block`` is a compile-time constant in numba.
    """

    offset: int
    size: int
    rows: int
    cols: int

    @property
    def stop(self) -> int:
        """One past the block's last entry."""
        return self.offset + self.size

    @property
    def slice(self) -> slice:
        """``slice(offset, stop)``."""
        return slice(self.offset, self.offset + self.size)

    def shifted(self, by: int) -> Block:
        """The same block ``by`` entries further on (a block of a nested layout)."""
        return Block(self.offset + int(by), self.size, self.rows, self.cols)


def _blocks(fields: Iterable[tuple[str, Shape]], where: str) -> tuple[dict[str, Block], dict[str, tuple], int]:
    blocks: dict[str, Block] = {}
    shapes: dict[str, tuple] = {}
    offset = 0
    for name, shape in fields:
        if not isinstance(name, str) or not name:
            raise ValueError(f"{where}: block names must be non-empty strings, got {name!r}")
        if name in blocks:
            raise ValueError(f"{where}: block {name!r} declared twice")
        # np.ndim, not isinstance: a numpy integer or a 0-d array is a size too, an array a shape
        if np.ndim(shape) == 0:
            dims: tuple[int, ...] = (int(cast(int, shape)),)
        else:
            dims = tuple(int(d) for d in cast(Sequence[int], shape))
        if len(dims) not in (1, 2) or any(d < 0 for d in dims):
            raise ValueError(f"{where}: block {name!r} needs a shape n or (rows, cols) with sizes >= 0, got {shape!r}")
        rows, cols = (dims[0], 1) if len(dims) == 1 else dims
        blocks[name] = Block(offset, rows * cols, rows, cols)
        shapes[name] = dims
        offset += rows * cols
    return blocks, shapes, offset


class Layout:
    """Named blocks of a flat float64 vector, offsets computed from the declaration order.

    ``Layout(name, fields, per_agent=())``: ``fields`` and ``per_agent`` are sequences of
    ``(block name, shape)``; the per-agent part follows the fixed part, once per agent.
    """

    def __init__(self, name: str, fields: Iterable[tuple[str, Shape]], per_agent: Iterable[tuple[str, Shape]] = ()) -> None:
        self.name = name
        self._blocks, self._shapes, self.fixed_size = _blocks(fields, f"layout {name!r}")
        self._agent_blocks, self._agent_shapes, self.agent_size = _blocks(per_agent, f"layout {name!r} (per agent)")
        clash = set(self._blocks) & set(self._agent_blocks)
        if clash:
            raise ValueError(f"layout {name!r}: {sorted(clash)} declared both as fixed and per-agent blocks")

    # -- offsets ------------------------------------------------------------------------------
    def __getitem__(self, name: str) -> Block:
        """The fixed block ``name``."""
        try:
            return self._blocks[name]
        except KeyError:
            raise KeyError(f"layout {self.name!r} has no block {name!r}; blocks: {list(self._blocks)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._blocks or name in self._agent_blocks

    @property
    def names(self) -> list[str]:
        """Fixed block names, in order."""
        return list(self._blocks)

    @property
    def agent_names(self) -> list[str]:
        """Per-agent block names, in order."""
        return list(self._agent_blocks)

    def agent_block(self, name: str) -> Block:
        """Per-agent block ``name``, its offset relative to the start of an agent's part."""
        try:
            return self._agent_blocks[name]
        except KeyError:
            raise KeyError(f"layout {self.name!r} has no per-agent block {name!r}; blocks: {list(self._agent_blocks)}") from None

    def agent_offset(self, i: int, name: str) -> int:
        """Absolute offset of agent i's block ``name``."""
        return self.fixed_size + int(i) * self.agent_size + self.agent_block(name).offset

    def size(self, n_agents: int = 0) -> int:
        """Length of the packed vector (for ``n_agents`` agents if there is a per-agent part)."""
        if self.agent_size and n_agents < 0:
            raise ValueError(f"layout {self.name!r}: n_agents must be >= 0, got {n_agents}")
        return self.fixed_size + self.agent_size * int(n_agents)

    # -- Python-side access (checked) ------------------------------------------------------
    def view(self, buf: np.ndarray, name: str, agent: int | None = None) -> np.ndarray:
        """View of block ``name`` (of ``agent``'s part if given) in its declared shape; checks
        the vector's length."""
        if buf.ndim != 1:
            raise ValueError(f"layout {self.name!r}: expected a 1-D vector, got shape {buf.shape}")
        if agent is None:
            blk, dims = self[name], self._shapes[name]
            need = self.fixed_size
        else:
            blk, dims = self.agent_block(name), self._agent_shapes[name]
            blk = blk.shifted(self.fixed_size + int(agent) * self.agent_size)
            need = blk.stop
        if buf.shape[0] < max(need, blk.stop):
            raise ValueError(f"layout {self.name!r}: vector of length {buf.shape[0]} is too short for block {name!r} "
                             f"(ends at {blk.stop})")
        return buf[blk.offset : blk.stop].reshape(dims)

    def zeros(self, n_agents: int = 0) -> np.ndarray:
        """A new zero vector of this layout."""
        return np.zeros(self.size(n_agents))

    def table(self, n_agents: int = 0) -> str:
        """The layout as text: one line per block (offset, size, shape)."""
        lines = [f"{self.name}: {self.size(n_agents)} entries"]
        for name, blk in self._blocks.items():
            lines.append(f"  {blk.offset:5d}  {blk.size:5d}  {name} {self._shapes[name]}")
        for i in range(n_agents):
            for name, blk in self._agent_blocks.items():
                o = self.agent_offset(i, name)
                lines.append(f"  {o:5d}  {blk.size:5d}  agent {i}: {name} {self._agent_shapes[name]}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, fixed={self.names}, per_agent={self.agent_names})"
