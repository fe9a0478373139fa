"""One thread at a time inside objects that own a shared workspace.

A :class:`~es_impedance.control.controller.CartesianESController` computes kinematics in one
Pinocchio ``Data``; two threads inside it at once overwrite each other's intermediate
results (measured before this guard: 21 of 16,000 torques wrong by up to 6.1 N m, no
error). Methods decorated with :func:`exclusive` take the object's re-entrant lock
without waiting: the same thread may nest calls, a second thread gets
:class:`~es_impedance.exceptions.ConcurrentUseError` at once (never a wait, which would
hide a design error and add latency to a control loop). Cost: one uncontended
``RLock`` acquire/release and a wrapper call per guarded call; measured on a shared VM
(torque(), which nests two guarded calls): about 3 us of 22 us per call.
"""

from __future__ import annotations

import functools
import threading

from ..exceptions import ConcurrentUseError

__all__ = ["exclusive", "new_guard"]


def new_guard() -> threading.RLock:
    """The lock an object stores as ``_use_lock`` (re-entrant: nested calls pass)."""
    return threading.RLock()


def exclusive(method):
    """Decorate a method of an object with a ``_use_lock`` (see the module docstring)."""

    @functools.wraps(method)
    def guarded(self, *args, **kwargs):
        lock = self._use_lock
        if not lock.acquire(blocking=False):
            raise ConcurrentUseError(
                f"{type(self).__name__}.{method.__name__}: called from thread {threading.current_thread().name!r} "
                f"while another thread is inside this object; it owns one workspace, so results would be "
                f"wrong. Use one {type(self).__name__} (and one robot model) per thread."
            )
        try:
            return method(self, *args, **kwargs)
        finally:
            lock.release()

    return guarded
