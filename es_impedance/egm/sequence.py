"""Sequence numbers of EGM packets: lost, repeated, reordered or forged ones.

EgmHeader.seqno is a uint32 that the sender increments with every packet. A
:class:`SequenceFilter` accepts only packets newer than the last accepted one, so a
duplicate, a late (reordered) or a replayed packet is never used, and a single packet with
a forged or corrupted number cannot take the session over.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["SequenceFilter", "UINT32"]

#: EgmHeader.seqno and .tm are uint32: they wrap modulo this
UINT32 = 1 << 32


class SequenceFilter:
    """Accepts increasing uint32 sequence numbers (modulo 2**32: s is newer than the last
    accepted one when 0 < (s - last) mod 2**32 < 2**31) that advance by at most
    ``max_jump``; duplicates and older numbers are rejected.

    A larger jump (a forged or corrupted number, or a robot that restarted its count) is
    not trusted on one packet: the filter resynchronises to the new numbering only when
    ``resync_after`` consecutive packets agree with it (each at most ``max_jump`` past the
    previous one of the candidate run). Until then the old numbering keeps being
    accepted, so one packet with seqno + 2**31 - 1 can neither take the session over nor
    make every genuine packet after it look old. ``max_jump=None``: no jump limit.
    """

    def __init__(self, max_jump: int | None = 25, resync_after: int = 3) -> None:
        if max_jump is not None and (isinstance(max_jump, bool) or not isinstance(max_jump, (int, np.integer))
                                     or not 1 <= max_jump < (UINT32 >> 1)):
            raise InvalidInputError(f"max_jump: expected an integer in 1..2**31-1 or None, got {max_jump!r}")
        if isinstance(resync_after, bool) or not isinstance(resync_after, (int, np.integer)) or resync_after < 1:
            raise InvalidInputError(f"resync_after: expected an integer >= 1, got {resync_after!r}")
        self.max_jump = None if max_jump is None else int(max_jump)
        self.resync_after = int(resync_after)
        self.last: int | None = None
        self._candidate: int | None = None  # last seqno of a run of agreeing jumped packets
        self._run = 0
        self.resyncs = 0

    def reset(self) -> None:
        self.last = None
        self._candidate = None
        self._run = 0

    def _follows(self, seqno: int, last: int) -> bool:
        d = (seqno - last) % UINT32
        limit = (UINT32 >> 1) if self.max_jump is None else self.max_jump + 1
        return 0 < d < limit

    def newer(self, seqno: int) -> bool:
        """Would ``seqno`` be accepted as the next packet of the current numbering?"""
        return self.last is None or self._follows(int(seqno) % UINT32, self.last)

    def accept(self, seqno: int) -> bool:
        s = int(seqno) % UINT32
        if self.newer(s):
            self.last = s
            self._candidate, self._run = None, 0
            return True
        if self.max_jump is None or (s - self.last) % UINT32 == 0:
            return False  # an older number or a duplicate
        # a jump (forward beyond max_jump, or backward): a candidate numbering
        if self._candidate is not None and self._follows(s, self._candidate):
            self._run += 1
        else:
            self._run = 1
        self._candidate = s
        if self._run >= self.resync_after:
            self.last = s
            self._candidate, self._run = None, 0
            self.resyncs += 1
            return True
        return False

