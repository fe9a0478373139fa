"""Flat parameter layouts: named blocks of a 1-D float64 vector.

A layout is a list of :class:`Block` (name, shape, offset). ``views(theta)`` returns
reshaped views of a parameter vector ``theta`` of shape (n,) or of a population
matrix of shape (P, n); in the latter case every view has a leading P axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the most parameters one network (ICNN or damping MLP) may have: 10 million float64
#: (80 MB); a larger network is refused before anything is allocated (a MemoryError, or
#: the kernel's OOM killer, otherwise)
MAX_PARAMETERS = 10_000_000


@dataclass(frozen=True)
class Block:
    name: str
    shape: tuple[int, ...]
    offset: int
    size: int
    stop: int


class Layout:
    """Ordered named blocks; ``add`` appends and returns the block."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []
        self._by_name: dict[str, Block] = {}
        self.size = 0

    def add(self, name: str, shape: tuple[int, ...]) -> Block:
        shape = tuple(int(s) for s in shape)
        size = int(np.prod(shape)) if shape else 1
        block = Block(name, shape, self.size, size, self.size + size)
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


class ParameterOwner:
    """A network whose parameters are one flat float64 vector ``params`` laid out by
    ``layout``. Blocks whose last name component starts with "W" are weight matrices
    (xavier-uniform initialised); all others are biases (zero initialised)."""

    layout: Layout
    params: np.ndarray
    num_params: int

    def _allocate(self, seed) -> None:
        if self.layout.size > MAX_PARAMETERS:
            from ..exceptions import InvalidInputError

            hidden = getattr(self, "hidden", None)
            raise InvalidInputError(
                f"{getattr(self, 'HIDDEN_ARGUMENT', 'hidden')}: layer widths {list(hidden) if hidden is not None else '?'} make "
                f"{self.layout.size:,} parameters ({8 * self.layout.size / 1e9:.1f} GB as float64), more than "
                f"the {MAX_PARAMETERS:,} a policy may have; use narrower layers")
        self.num_params = self.layout.size
        self.params = np.zeros(self.num_params)
        self.init_params(seed)

    def init_params(self, seed=0) -> None:
        """Xavier-uniform weights, zero biases (as in the paper's code)."""
        rng = np.random.default_rng(seed)
        theta = np.zeros(self.num_params)
        for b in self.layout.blocks:
            if b.name.rsplit(".", 1)[-1].startswith("W"):
                theta[b.offset : b.stop] = xavier_uniform(rng, b.shape).ravel()
        self.params[:] = theta

    def get_params(self) -> np.ndarray:
        return self.params.copy()

    def set_params(self, theta) -> None:
        from .._validation import param_vector

        self.params[:] = param_vector(theta, "theta", self.num_params)

    def bind(self, buffer: np.ndarray) -> None:
        """Use ``buffer`` (a view into a policy's parameter vector) as storage."""
        if buffer.shape != (self.num_params,):
            from ..exceptions import InvalidInputError

            raise InvalidInputError(f"buffer: expected shape ({self.num_params},), got {buffer.shape}")
        buffer[:] = self.params
        self.params = buffer


def xavier_uniform(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    """Glorot/Xavier uniform U(-a, a), a = sqrt(6 / (fan_in + fan_out)) for a (out, in) matrix."""
    fan_out, fan_in = shape
    a = np.sqrt(6.0 / (fan_in + fan_out))
    return rng.uniform(-a, a, size=shape)
