"""Flat parameter layouts: named blocks of a 1-D float64 vector.

A layout is a list of :class:`Block` (name, shape, offset). ``views(theta)`` returns
reshaped views of a parameter vector ``theta`` of shape (n,) or of a population
matrix of shape (P, n); in the latter case every view has a leading P axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Block:
    name: str
    shape: tuple[int, ...]
    offset: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape)) if self.shape else 1

    @property
    def stop(self) -> int:
        return self.offset + self.size


class Layout:
    """Ordered named blocks; ``add`` appends and returns the block."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []
        self._by_name: dict[str, Block] = {}
        self.size = 0

    def add(self, name: str, shape: tuple[int, ...]) -> Block:
        block = Block(name, tuple(int(s) for s in shape), self.size)
        self.blocks.append(block)
        self._by_name[name] = block
        self.size = block.stop
        return block

    def __getitem__(self, name: str) -> Block:
        return self._by_name[name]

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def view(self, theta: np.ndarray, name: str) -> np.ndarray:
        b = self._by_name[name]
        return theta[..., b.offset : b.stop].reshape(theta.shape[:-1] + b.shape)

    def describe(self, base: int = 0) -> list[dict]:
        """Human-readable table: name, shape, [start, stop) in the flat vector."""
        return [
            {"name": b.name, "shape": list(b.shape), "start": base + b.offset, "stop": base + b.stop}
            for b in self.blocks
        ]


def xavier_uniform(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Glorot/Xavier uniform U(-a, a), a = sqrt(6 / (fan_in + fan_out)) for a (out, in) matrix."""
    fan_out, fan_in = shape
    a = np.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-a, a, size=shape)
