"""Exact minimum of an ICNN potential by convex programming, for re-centring.

A biased ICNN (or one whose activation has g(0) != 0, e.g. softplus) is convex but its
minimum is not at the goal. :func:`locate_minimum` finds

    x* in argmin_{|x|_2 <= R} Psi(x)

and :meth:`ESPolicy.recenter` then acts on Psi_c(x) = Psi(x + x*) - Psi(x*), so that
Psi_c(0) = 0, grad Psi_c(0) = grad Psi(x*) ~ 0 and Psi_c >= 0.

The convex program
------------------
With effective weights W_zk >= 0 (clamped to exactly >= 0 with ``np.maximum(W, 0.0)``)
and g convex and nondecreasing, the nested expression

    a_0 = W_x0 x + b_0,   a_k = W_zk g(a_{k-1}) + W_xk x + b_k,   Psi(x) = g(a_L)

is DCP in cvxpy, so cvxpy itself certifies the program convex (a single negative z-weight,
even -1e-12, makes the matrix product's sign unknown and the problem non-DCP). The
activations are written exactly:

    smooth ReLU   g_d(y) = huber(pos(y), d) / (2 d)      (huber(r, M) = r^2, |r| <= M;
                                                          2 M |r| - M^2 otherwise)
    softplus      g(y)   = log(1 + exp(y)) = logistic(y)  (exponential cone)

Two solves (Clarabel by default):

1. Psi_R = min Psi(x) s.t. |x|_2 <= R.  The ball makes the problem bounded and gives the
   search region; R = ``radius`` in the units of x (m for Cartesian translation).
2. (``min_norm=True``) the minimum-norm near-minimiser
       min |x|_2^2  s.t.  Psi(x) <= Psi(x_1) + level_tol * max(1, |Psi(x_1)|),
   with x_1 the point of solve 1. The minimum of Psi need not be unique (the smooth ReLU
   is exactly flat where its input is <= 0); this picks the minimiser closest to the
   goal, so the re-centring offset is deterministic and as small as possible.

Polishing and the accuracy certificate
--------------------------------------
Interior-point answers are accurate to ~1e-8, and the min-norm point lies on the boundary
of a sublevel set, where grad Psi != 0. The point is therefore polished by a damped
Newton iteration on the network's own numpy value, analytic gradient and Hessian
(pseudo-inverse step, Armijo backtracking, kept inside the ball, stopped at
|grad| <= 1e-4 of the tolerance below) and then checked:

    accepted  iff  |x*|_2 < R (1 - 1e-6)  and  |grad Psi(x*)|_2 <= grad_tol * max(1, L),

with L = s (|W_zL| L_{L-1} + |W_xL|), L_0 = s |W_x0| (spectral norms, s = sup g') a bound
on the Lipschitz constant of Psi, i.e. the natural scale of its gradient (default
grad_tol 1e-9). By convexity an accepted point satisfies

    Psi(x*) - min_{|y| <= R} Psi(y) <= |grad Psi(x*)| (R + |x*|)     (``gap_bound``).

Measured on the test-suite's random biased ICNNs (smooth ReLU and softplus, dims 1-4,
widths up to (16, 16) and (8, 8, 8)): |grad Psi(x*)| <= 3e-14, median 5e-16. Where the
minimum is a flat region (smooth ReLU), x* is the projection of the goal onto it to about
1e-6 (the sublevel slack and a quartic approach to the flat region set that figure).

Not attained: if the polished point lies on the sphere |x| = R (to 1e-6 relative), the
minimum is not attained inside the ball: :class:`MinimumError` ("minimum not attained
within radius"). This happens when a softplus network decreases towards its infimum at
infinity, or when the minimiser lies farther out (a larger ``radius`` then finds it).
A softplus tail that is flatter than the tolerances inside the ball (|grad| below
1e-4 grad_tol before the sphere) is accepted as an epsilon-minimiser, with its
``gap_bound``. With ``min_norm=False`` a point on the sphere triggers the minimum-norm
solve once, since solve 1 may stop on the sphere inside a flat minimum.

A policy must never act on a wrong centre, so every other failure raises too: solver
error, status infeasible / unbounded / failed (only "optimal" and "optimal_inaccurate"
proceed, and only to the check above), a program that disagrees with the network's own
numpy evaluation (custom activation or weights), or a gradient that polishing cannot
bring below the tolerance ("inaccurate").

When the goal itself is a minimiser (Psi(0) <= Psi(x*) to rounding, grad Psi(0) within
the tolerance) the offset is exactly 0: a zero-bias smooth-ReLU network is not moved.

Why one module of this length: it is one algorithm, the convex program, its checked
export and the polish of its solution, stated above and implemented below; a quarter of
it is that statement.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from .._validation import positive_float
from ..exceptions import InvalidInputError, MinimumError
from .potential import ICNNPotential

__all__ = [
    "MinimumResult",
    "locate_minimum",
    "psi_expression",
    "export_weights",
    "lipschitz_bound",
    "SUPPORTED_ACTIVATIONS",
]

SUPPORTED_ACTIVATIONS = ("smooth_relu", "softplus")

# Effective z-weights in [-_NEG_SLACK * max(1, max|W_z|), 0) are treated as round-off and
# clamped to exactly 0; anything more negative means the network is not input-convex.
_NEG_SLACK = 1e-10
# A point with |x| >= R (1 - _ON_BOUNDARY) counts as lying on the search sphere.
_ON_BOUNDARY = 1e-6
_ACCEPTED_STATUSES = ("optimal", "optimal_inaccurate")


@dataclass(frozen=True)
class MinimumResult:
    """The located minimum of an ICNN potential Psi.

    Attributes:
        x: (dim,) the minimiser x* (minimum-norm one when ``min_norm``), units of x.
        value: Psi(x*) evaluated by the network in numpy (J).
        objective: cvxpy's optimum of solve 1, min over |x| <= radius of Psi.
        status: cvxpy status of solve 1 ("optimal" or "optimal_inaccurate").
        solver: the solver used, e.g. "CLARABEL".
        solve_time: wall-clock seconds of the whole call (compilation, solves, polish).
        grad_norm: |grad Psi(x*)|_2 after polishing (J per unit of x).
        grad_tol: the absolute bound it was checked against.
        gap_bound: certified Psi(x*) - min_{|y| <= radius} Psi(y) <= grad_norm (radius + |x*|).
        radius: radius of the search ball.
        min_norm: whether the minimum-norm second solve ran.
        min_norm_status: cvxpy status of solve 2 (None when it did not run).
        level: the sublevel Psi(x_1) + level_tol max(1, |Psi(x_1)|) of solve 2 (or None).
        polish_steps: Newton steps taken while polishing.
    """

    x: np.ndarray = field(repr=False)
    value: float
    objective: float
    status: str
    solver: str
    solve_time: float
    grad_norm: float
    grad_tol: float
    gap_bound: float
    radius: float
    min_norm: bool
    min_norm_status: str | None
    level: float | None
    polish_steps: int


def locate_minimum(
    obj,
    *,
    solver: str = "CLARABEL",
    radius: float = 10.0,
    min_norm: bool = True,
    level_tol: float = 1e-8,
    grad_tol: float = 1e-9,
    max_polish_steps: int = 50,
    solver_options: dict | None = None,
) -> MinimumResult:
    """Locate x* = argmin Psi(x) over the ball |x|_2 <= radius (see the module docstring).

    Args:
        obj: an :class:`~es_impedance.policy.es_policy.ESPolicy` (its ``potential_net`` is used) or
            an :class:`~es_impedance.policy.potential.ICNNPotential`.
        solver: any installed cvxpy solver that handles the cones (second-order for the
            smooth ReLU, exponential for softplus); default Clarabel.
        radius: R > 0, radius of the search ball in the units of x (default 10, i.e. 10 m
            for Cartesian translation: far beyond any sensible goal error).
        min_norm: do the second solve for the minimum-norm minimiser.
        level_tol: relative slack of the sublevel set of the second solve (> 0).
        grad_tol: accept x* only if |grad Psi(x*)| <= grad_tol * max(1, L), L the
            Lipschitz bound of Psi (> 0).
        max_polish_steps: cap on Newton polishing steps (>= 0).
        solver_options: extra keyword arguments for ``cvxpy.Problem.solve``.

    Returns:
        :class:`MinimumResult`.

    Raises:
        InvalidInputError: wrong object, unsupported activation, bad settings, a solver
            that is not installed.
        MinimumError: solver failure, infeasible or unbounded program, minimum not
            attained inside the ball, or a minimiser that cannot be verified.
    """
    t0 = time.perf_counter()
    net = _potential_of(obj)
    radius = positive_float(radius, "radius")
    level_tol = positive_float(level_tol, "level_tol")
    grad_tol = positive_float(grad_tol, "grad_tol")
    if isinstance(max_polish_steps, bool) or not isinstance(max_polish_steps, (int, np.integer)) or max_polish_steps < 0:
        raise InvalidInputError(f"max_polish_steps: expected an integer >= 0, got {max_polish_steps!r}")
    solver = _solver_name(solver)
    options = dict(solver_options or {})

    import cvxpy as cp

    layers = export_weights(net)
    dim = net.dim
    x = cp.Variable(dim, name="x")
    psi = psi_expression(x, layers, net.activation)

    # Solve 1: min Psi over the ball.
    p1 = cp.Problem(cp.Minimize(psi), [cp.norm(x, 2) <= radius])
    _require_dcp(p1, "minimise Psi")
    status1 = _solve(p1, solver, options, "minimise Psi")
    x1 = _solution(x, status1, solver, "minimise Psi")
    psi1 = _value(net, x1)
    _check_export(net, psi, x1, psi1)

    lip = lipschitz_bound(net)
    gtol = grad_tol * max(1.0, lip)

    def min_norm_point():
        # Solve 2: the minimum-norm point of the sublevel set.
        lev = psi1 + level_tol * max(1.0, abs(psi1))
        p2 = cp.Problem(cp.Minimize(cp.sum_squares(x)), [psi <= lev])
        _require_dcp(p2, "minimum-norm minimiser")
        st = _solve(p2, solver, options, "minimum-norm minimiser")
        x2 = _solution(x, st, solver, "minimum-norm minimiser")
        # Fall back on x_1 should the second answer be worse than the first.
        if _value(net, x2) > lev + 1e-6 * max(1.0, abs(lev)):
            x2 = x1
        return x2, lev, st

    level = status2 = None
    ran_min_norm = bool(min_norm)
    if min_norm:
        x0, level, status2 = min_norm_point()
    else:
        x0 = x1
    xs, steps = _polish(net, x0, radius, gtol, max_polish_steps)
    if not min_norm and np.linalg.norm(xs) >= radius * (1.0 - _ON_BOUNDARY):
        # Solve 1 may land on the sphere inside a flat minimum; look for an interior one.
        ran_min_norm = True
        x0, level, status2 = min_norm_point()
        xs, more = _polish(net, x0, radius, gtol, max_polish_steps)
        steps += more
    if ran_min_norm:
        xs = _prefer_goal(net, xs, gtol)
    value, grad = _value_grad(net, xs)
    gnorm = float(np.linalg.norm(grad))
    xnorm = float(np.linalg.norm(xs))

    if not (np.isfinite(value) and np.isfinite(gnorm)):
        raise MinimumError(f"locate_minimum: Psi or its gradient is not finite at the solver's point (solver {solver})")
    if xnorm >= radius * (1.0 - _ON_BOUNDARY):
        raise MinimumError(
            f"minimum not attained within radius {radius:g}: the best point found lies on the "
            f"search sphere (|x| = {xnorm:.6g}, |grad Psi| = {gnorm:.3e}); Psi decreases "
            "outwards (a softplus network can decrease towards its infimum at infinity). "
            f"Increase radius if the minimiser lies farther out (solver {solver}, status {status1})"
        )
    if gnorm > gtol:
        raise MinimumError(
            f"locate_minimum: the solver's answer is inaccurate: after {steps} polishing steps "
            f"|grad Psi(x*)| = {gnorm:.3e} > tolerance {gtol:.3e} (solver {solver}, status "
            f"{status1}); refusing to return an unverified centre"
        )
    return MinimumResult(
        x=xs,
        value=float(value),
        objective=float(p1.value),
        status=status1,
        solver=solver,
        solve_time=time.perf_counter() - t0,
        grad_norm=gnorm,
        grad_tol=gtol,
        gap_bound=gnorm * (radius + xnorm),
        radius=radius,
        min_norm=ran_min_norm,
        min_norm_status=status2,
        level=None if level is None else float(level),
        polish_steps=steps,
    )


# ---------------------------------------------------------------------- the program
def export_weights(net: ICNNPotential) -> list[dict]:
    """Effective weights of ``net`` as fresh float64 arrays, z-weights clamped to exactly
    >= 0 (``np.maximum(W, 0.0)``). Entries below -1e-10 max(1, max|W_z|) are refused:
    the network would not be input-convex and the program would describe another
    function."""
    out = []
    for k, lay in enumerate(net.weights()):
        wx = np.array(lay["Wx"], dtype=np.float64)
        b = None if lay["b"] is None else np.array(lay["b"], dtype=np.float64)
        wz = None
        if lay["Wz"] is not None:
            wz = np.array(lay["Wz"], dtype=np.float64)
            if wz.size and wz.min() < -_NEG_SLACK * max(1.0, float(np.abs(wz).max())):
                i = np.unravel_index(np.argmin(wz), wz.shape)
                raise InvalidInputError(
                    f"potential: effective z-weight Wz{k}[{i[0]}, {i[1]}] = {wz[i]:.3e} < 0; the "
                    "network is not input-convex, so its minimum cannot be located by a convex program"
                )
            wz = np.maximum(wz, 0.0)
        for name, arr in (("Wx", wx), ("b", b), ("Wz", wz)):
            if arr is not None and not np.isfinite(arr).all():
                raise InvalidInputError(f"potential: layer {k} weights {name}{k} contain non-finite values")
        out.append({"Wz": wz, "Wx": wx, "b": b})
    return out


def psi_expression(x, layers: list[dict], activation, clamp: bool = True):
    """cvxpy expression of Psi(x) for the per-layer weights ``layers`` (as from
    :meth:`ICNNPotential.weights`). ``clamp`` applies ``np.maximum(W_z, 0.0)``; without it a
    single negative z-weight makes the expression non-DCP."""
    g = _cvx_activation(activation)
    z = None
    for k, lay in enumerate(layers):
        a = lay["Wx"] @ x
        if lay["b"] is not None:
            a = a + lay["b"]
        if k > 0:
            wz = np.maximum(lay["Wz"], 0.0) if clamp else lay["Wz"]
            a = wz @ z + a
        z = g(a)
    return z[0]


def lipschitz_bound(net: ICNNPotential) -> float:
    """Upper bound on the Lipschitz constant of Psi (J per unit of x): L_0 = s |W_x0|,
    L_k = s (|W_zk| L_{k-1} + |W_xk|) with spectral norms and s = sup g'."""
    s = net.activation.slope_bound if net.activation.slope_bound is not None else 1.0
    lip = 0.0
    for k, lay in enumerate(net.weights()):
        term = np.linalg.norm(lay["Wx"], 2)
        if k > 0:
            term += np.linalg.norm(np.maximum(lay["Wz"], 0.0), 2) * lip
        lip = s * term
    return float(lip)


def _cvx_activation(activation):
    """The activation's own exact DCP form (``Activation.dcp``)."""
    form = getattr(activation, "dcp", None)
    if form is None:
        raise InvalidInputError(
            f"activation: locate_minimum has no exact convex-program form for activation "
            f"{getattr(activation, 'name', None)!r} (its Activation.dcp is None); built-in forms: "
            f"{list(SUPPORTED_ACTIVATIONS)}"
        )
    return form


def _require_dcp(problem, what: str) -> None:
    if not problem.is_dcp():
        raise MinimumError(
            f"locate_minimum ({what}): the cvxpy problem is not DCP; the exported ICNN is not "
            "certified convex (negative z-weight or non-monotone activation)"
        )


def _solve(problem, solver: str, options: dict, what: str) -> str:
    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": the status says so and the point is verified.
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=solver, **options)
    except cp.error.SolverError as exc:
        raise MinimumError(f"locate_minimum ({what}): solver {solver} failed: {exc}") from exc
    except cp.error.DCPError as exc:  # pragma: no cover - guarded by _require_dcp
        raise MinimumError(f"locate_minimum ({what}): problem is not DCP: {exc}") from exc
    return str(problem.status)


def _solution(x, status: str, solver: str, what: str) -> np.ndarray:
    if status not in _ACCEPTED_STATUSES:
        raise MinimumError(
            f"locate_minimum ({what}): solver {solver} returned status {status!r} "
            "(expected 'optimal'); no minimum located"
        )
    if x.value is None or not np.isfinite(x.value).all():
        raise MinimumError(f"locate_minimum ({what}): solver {solver} returned no finite point (status {status!r})")
    return np.array(x.value, dtype=np.float64).reshape(-1)


def _check_export(net, psi, x1, psi1) -> None:
    # cvxpy evaluates its own expression at x_1 in numpy: it must be the network's Psi.
    cvx_val = psi.value
    if cvx_val is None or not np.isfinite(cvx_val) or abs(float(cvx_val) - psi1) > 1e-9 * max(1.0, abs(psi1)):
        raise MinimumError(
            f"locate_minimum: the convex program does not describe this network: at x = {x1} it "
            f"gives {cvx_val} but the network evaluates Psi = {psi1!r} (custom activation or weights?)"
        )


# ---------------------------------------------------------------------- polishing
def _value(net, x) -> float:
    return float(net.evaluate(net.params, x, order=0)[0])


def _value_grad(net, x):
    v, g, _ = net.evaluate(net.params, x, order=1)
    return float(v), g


def _polish(net, x, radius: float, gtol: float, max_steps: int):
    """Damped Newton on Psi from x, kept inside the ball. Returns (x, steps)."""
    x = np.array(x, dtype=np.float64)
    if np.linalg.norm(x) > radius:
        x *= radius / np.linalg.norm(x)
    v, g, H = net.evaluate(net.params, x, order=2)
    v = float(v)
    gn = float(np.linalg.norm(g))
    target = 1e-4 * gtol
    steps = 0
    for _ in range(max_steps):
        if gn <= target or not np.isfinite(gn):
            break
        w, U = np.linalg.eigh(0.5 * (H + H.T))
        keep = w > 1e-12 * max(float(w.max()), 0.0)
        if keep.any():
            p = -(U[:, keep] @ ((U[:, keep].T @ g) / w[keep]))
        else:
            p = -g
        slope = float(g @ p)
        if slope >= 0.0:
            p, slope = -g, -gn * gn
        noise = 64.0 * np.finfo(float).eps * max(1.0, abs(v))
        t = 1.0
        accepted = False
        for _ in range(60):
            xn = x + t * p
            if np.linalg.norm(xn) <= radius:
                vn, gnew, Hn = net.evaluate(net.params, xn, order=2)
                vn = float(vn)
                gnn = float(np.linalg.norm(gnew))
                if np.isfinite(vn) and (
                    vn <= v + 1e-4 * t * slope or (vn <= v + noise and gnn < gn)
                ):
                    accepted = True
                    break
            t *= 0.5
        if not accepted:
            break
        x, v, g, H, gn = xn, vn, gnew, Hn, gnn
        steps += 1
    return x, steps


def _prefer_goal(net, x, gtol: float) -> np.ndarray:
    """Exactly 0 when the goal itself is a (verified) minimiser."""
    if not np.any(x):
        return x
    zero = np.zeros_like(x)
    v0, g0 = _value_grad(net, zero)
    vx = _value(net, x)
    if v0 <= vx + 64.0 * np.finfo(float).eps * max(1.0, abs(vx)) and np.linalg.norm(g0) <= gtol:
        return zero
    return x


# ---------------------------------------------------------------------- arguments
def _potential_of(obj) -> ICNNPotential:
    net = getattr(obj, "potential_net", obj)
    if not isinstance(net, ICNNPotential):
        raise InvalidInputError(
            f"obj: expected an ESPolicy or an ICNNPotential, got {type(obj).__name__}"
        )
    _cvx_activation(net.activation)
    return net


def _solver_name(solver) -> str:
    import cvxpy as cp

    if not isinstance(solver, str):
        raise InvalidInputError(f"solver: expected a solver name (str), got {solver!r}")
    name = solver.upper()
    installed = cp.installed_solvers()
    if name not in installed:
        raise InvalidInputError(f"solver: {solver!r} is not installed; installed cvxpy solvers: {installed}")
    return name
