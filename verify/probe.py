"""The probe of the policy checks: validated, counted calls of the policy protocol, and
the rounding scale of a re-centred potential.

Every check takes ANY object with the policy protocol (see :mod:`verify.search`) and calls
it only through a :class:`Probe`: outputs are checked for shape, finiteness and dtype, every
evaluated state is counted, and a failing batch call is narrowed down to the offending state
(:class:`PolicyEvaluationError` carries it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import strategies as vst

__all__ = ["EPS", "PolicyEvaluationError", "Probe", "measured_rounding_offset"]

#: float64 machine epsilon
EPS = float(np.finfo(np.float64).eps)


class PolicyEvaluationError(RuntimeError):
    """A policy method raised or returned a malformed/non-finite result during a check."""

    def __init__(self, message: str, state: dict | None = None):
        super().__init__(message)
        self.state = state


class Probe:
    """Calls the policy protocol, validates the outputs (shape, finite, float64), counts
    evaluations and pins down the offending state when a batch call fails."""

    def __init__(self, policy: Any):
        try:
            self.dim = int(policy.dim)
        except Exception as exc:  # noqa: BLE001 - any failure means no protocol
            raise PolicyEvaluationError(f"policy.dim: not available ({type(exc).__name__}: {exc})") from None
        if self.dim < 1:
            raise PolicyEvaluationError(f"policy.dim: expected a positive integer, got {policy.dim!r}")
        for name in ("potential", "potential_grad", "damping", "action"):
            if not callable(getattr(policy, name, None)):
                raise PolicyEvaluationError(f"policy.{name}: missing (the policy protocol needs it)")
        self.policy = policy
        self.has_hessian = callable(getattr(policy, "potential_hessian", None))
        self.evaluations = 0
        self._scales: tuple[float, float] | None = None

    @property
    def offset_norm(self) -> float:
        """|x*| (m) of the rounding scale (see :func:`_centering_scales`; computed on first use)."""
        return self._rounding_scales()[0]

    @property
    def energy_offset(self) -> float:
        """|Psi(x*)| (J) of the rounding scale (see :func:`_centering_scales`)."""
        return self._rounding_scales()[1]

    def _rounding_scales(self) -> tuple[float, float]:
        if self._scales is None:
            self._scales = (0.0, 0.0)  # while measuring, and when the measurement fails
            try:
                self._scales = _centering_scales(self.policy, self)
            except PolicyEvaluationError:
                pass  # the checks that evaluate the failing method report it themselves
        return self._scales

    def _call(self, method: str, args: tuple, shape: tuple) -> np.ndarray:
        fn = getattr(self.policy, method)
        n = int(np.prod(args[0].shape[:-1])) if args[0].ndim > 1 else 1
        self.evaluations += n
        try:
            out = np.asarray(fn(*args), dtype=np.float64)
        except Exception as exc:  # noqa: BLE001 - a policy error is a finding, not a crash
            raise PolicyEvaluationError(
                f"policy.{method} raised {type(exc).__name__}: {exc}", self._locate(method, args)
            ) from exc
        if out.shape != shape:
            raise PolicyEvaluationError(
                f"policy.{method}: expected output shape {shape}, got {out.shape}", _args_state(method, args, 0)
            )
        if not np.isfinite(out).all():
            idx = np.argwhere(~np.isfinite(out.reshape(n, -1)))[0][0] if n > 1 else 0
            raise PolicyEvaluationError(
                f"policy.{method}: returned a non-finite value", _args_state(method, args, int(idx))
            )
        return out

    def _locate(self, method: str, args: tuple) -> dict | None:
        if args[0].ndim < 2:
            return _args_state(method, args, None)
        fn = getattr(self.policy, method)
        for i in range(args[0].shape[0]):
            try:
                fn(*(a[i] for a in args))
            except Exception:  # noqa: BLE001
                return _args_state(method, args, i)
        return _args_state(method, args, 0)

    def V(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential", (x,), x.shape[:-1])

    def G(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential_grad", (x,), x.shape)

    def H(self, x: np.ndarray) -> np.ndarray:
        return self._call("potential_hessian", (x,), x.shape + (self.dim,))

    def D(self, v: np.ndarray) -> np.ndarray:
        return self._call("damping", (v,), v.shape + (self.dim,))

    def U(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self._call("action", (x, v), x.shape)

    def reference_force(self, length_scale: float, velocity_scale: float, seed: int = 0) -> float:
        """F_ref: the largest |grad V_d| at radius length_scale and |D(v) v| at speed
        velocity_scale over the coordinate axes and 8 random directions, N. Used as an
        absolute rounding floor relative to the policy's own force magnitude."""
        rng = np.random.default_rng(seed)
        dirs = np.concatenate([np.eye(self.dim), -np.eye(self.dim), vst.unit_rows(rng, 8, self.dim, 0.0)])
        g = self.G(dirs * length_scale)
        v = dirs * velocity_scale
        Dv = np.einsum("bij,bj->bi", self.D(v), v)
        return float(max(np.max(np.linalg.norm(g, axis=-1)), np.max(np.linalg.norm(Dv, axis=-1))))

    def force_scale(self, x: np.ndarray) -> np.ndarray:
        """|Psi(x*)| / (|x| + |x*|) (0 without an offset), N: the magnitude of the gradient
        terms that cancel in a re-centred potential's gradient."""
        if self.offset_norm == 0.0:
            return np.zeros(x.shape[:-1])
        return self.energy_offset / (np.linalg.norm(x, axis=-1) + self.offset_norm)

    def energy_scale(self, x: np.ndarray, V: np.ndarray, G: np.ndarray) -> np.ndarray:
        """E(x) = |V| + |grad V| (|x| + |x*|) + |Psi(x*)| (see module docstring), J."""
        return (
            np.abs(V)
            + np.linalg.norm(G, axis=-1) * (np.linalg.norm(x, axis=-1) + self.offset_norm)
            + self.energy_offset
        )


def _args_state(method: str, args: tuple, i: int | None) -> dict:
    names = ("v",) if method == "damping" else ("x", "v")
    if i is None:
        return {n: np.asarray(a).tolist() for n, a in zip(names, args)}
    return {n: np.asarray(a)[i].tolist() for n, a in zip(names, args)}


def _centering_scales(policy: Any, probe: "Probe") -> tuple[float, float]:
    """(|x*|, |Psi(x*)|): the rounding scale of a re-centred potential V = Psi(x + x*) - Psi(x*).

    From the policy's canonical artefact when it has one (verify.artefact.trusted_centering),
    never from what the object declares about itself. For a black box it is *measured*
    (:func:`measured_rounding_offset`): a black box only widens the tolerances by being
    imprecise for real, and never beyond 100 times its own energy at unit distance."""
    from .artefact import TrustedView, artefact_of, trusted_centering

    if isinstance(policy, TrustedView):
        if policy.centering is not None or policy.canonical:
            return trusted_centering(policy)
    elif artefact_of(policy) is not None:
        return trusted_centering(policy)
    return measured_rounding_offset(probe)


def measured_rounding_offset(probe: "Probe", samples: int = 48, length_scale: float = 1.0) -> tuple[float, float]:
    """(0, E0) for a black box: E0 = n / eps with n the largest rounding residual
    |V(x (1 + d)) - V(x) - d grad V(x).x| (d = 2^-26) at states 1e-9 .. 1e-5 length_scale from
    the goal, where the true residual is ~1e-30 of V: what is left is the rounding of the terms
    that cancel in V (|Psi(x*)| eps for a re-centred potential, ~0 otherwise). Capped at
    100 max |V| at unit distance."""
    rng = np.random.default_rng(0)
    e = vst.unit_rows(rng, samples, probe.dim, 0.0)
    r = length_scale * 10.0 ** rng.uniform(-9.0, -5.0, samples)
    x = e * r[:, None]
    d = 2.0 ** -26
    Vx = probe.V(x)
    Vy = probe.V(x * (1.0 + d))
    Gx = probe.G(x)
    resid = np.abs(Vy - Vx - d * np.sum(Gx * x, axis=-1))
    n = float(np.max(resid)) if resid.size else 0.0
    ref = float(np.max(np.abs(probe.V(e[:8] * length_scale))))
    e0 = min(n / EPS, 100.0 * ref)
    if not (math.isfinite(e0) and e0 > 0.0):
        return 0.0, 0.0
    return 0.0, e0  # no offset is known: E(x) gains E0 only (and the force scale stays 0)
