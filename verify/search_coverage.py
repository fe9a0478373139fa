"""What a domain search covered: the sampling distribution over the stated domain and the
smallest violation regions it would have hit with probability >= 95 %.

The domain falsifier (verify.falsifier) draws its covering samples from a *ball mixture*
over a ball of radius R in dimension d (positions |x| <= workspace, velocities
|v| <= max_speed): ``n_uniform`` points uniform in the ball and ``n_log`` points with a
uniformly random direction and a log-uniform radius in [R 10^-k, R] (k ``decades``: the
neighbourhood of the goal at every scale). Samples are independent, so a region whose
probability under one draw is q is missed by all of them with probability prod (1 - q).

Statements (each "hit with probability >= 95 %", i.e. P(miss) <= 0.05):

* **volume fraction**: any measurable region occupying a fraction >= p of the domain's
  volume, p = 1 - 0.05^(1 / n_uniform) (about 3 / n_uniform; only the uniform samples
  count: the log-radial ones avoid |x| < R 10^-k);
* **ball at distance <= D**: any ball of radius >= r(D) lying in the domain with its centre
  within D of the origin. The per-draw probability of a ball B(c, r), |c| = s, is
  q_u = (r / R)^d for a uniform draw and, for a log-radial draw,
  q_l = int rho(t) sigma(t) dt with rho(t) = 1 / (t ln 10^k) and sigma(t) the fraction of
  the sphere |x| = t inside B(c, r) (a spherical cap, regularised incomplete beta
  function); r(D) is the smallest r with 1 - (1 - q_u)^n_u (1 - q_l)^n_l >= 0.95 at every
  centre distance on a grid of [0, min(D, R - r)] (the worst is the farthest);
* **cone of directions** (velocity searches: every draw has a uniform direction): any cone
  of half-angle >= theta about any axis, theta the cap whose area fraction is
  1 - 0.05^(1 / n);
* **jump surface** (segment searches): a surface of area >= A inside the domain is crossed
  by one of the n_uniform uniformly placed segments (random direction, mean length
  E[delta]) with probability >= 95 % for A = p Vol / (E[delta] c_d), c_d = E|cos| the
  mean |cosine| between a random direction and the surface normal (Crofton's formula,
  exact for planar pieces; a sphere of radius r has area d V_d r^(d-1)).

"Hit" means a covering sample lies in the region; whether that sample shows the violation
depends on the criterion (stated in each check's margin meaning). The local search that
follows can only improve on the covering, so the statements are lower bounds.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.special import betainc, gammaln

__all__ = ["CONFIDENCE", "BallMixture", "fraction_95", "cap_fraction", "ball_hit_probability", "ball_radius_95",
           "cone_half_angle_95", "surface_area_95", "position_coverage", "direction_coverage", "segment_coverage",
           "join_statements"]

#: the probability each statement is made with
CONFIDENCE = 0.95
_MISS = 1.0 - CONFIDENCE


class BallMixture:
    """The covering distribution over the ball |y| <= radius in ``dim`` dimensions: the
    first n // 2 draws uniform in the ball, the rest with uniform direction and
    log-uniform radius in [radius 10^-decades, radius]."""

    def __init__(self, dim: int, radius: float, decades: float = 3.0):
        self.dim = int(dim)
        self.radius = float(radius)
        self.decades = float(decades)

    @staticmethod
    def split(n: int) -> tuple[int, int]:
        """(uniform draws, log-radial draws) of n."""
        return n // 2, n - n // 2

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        n_u, n_l = self.split(int(n))
        r_u = self.radius * rng.uniform(0.0, 1.0, n_u) ** (1.0 / self.dim)
        r_l = self.radius * 10.0 ** rng.uniform(-self.decades, 0.0, n_l)
        e = rng.standard_normal((n_u + n_l, self.dim))
        nrm = np.linalg.norm(e, axis=-1, keepdims=True)
        e = e / np.where(nrm > 0, nrm, 1.0)
        return e * np.concatenate([r_u, r_l])[:, None]

    def describe(self, n: int, unit: str) -> str:
        n_u, n_l = self.split(int(n))
        lo = self.radius * 10.0 ** -self.decades
        return (f"{n_u} uniform in the ball of radius {self.radius:.4g} {unit} and {n_l} with uniform direction and "
                f"log-uniform radius in [{lo:.3g}, {self.radius:.4g}] {unit}")

    def to_dict(self, n: int, unit: str) -> dict:
        n_u, n_l = self.split(int(n))
        return {"samples": int(n), "uniform": n_u, "log_radial": n_l, "radius": self.radius, "unit": unit,
                "log_radial_range": [self.radius * 10.0 ** -self.decades, self.radius], "dimension": self.dim,
                "distribution": self.describe(n, unit)}


def fraction_95(n: int) -> float:
    """p = 1 - 0.05^(1/n): a region of probability >= p per draw is hit by one of n
    independent draws with probability >= 95 % (1.0 for n = 0: nothing is covered)."""
    if n <= 0:
        return 1.0
    return float(-math.expm1(math.log(_MISS) / n))


def cap_fraction(dim: int, cos_half_angle) -> np.ndarray:
    """Fraction of the unit sphere in R^dim within angle theta of an axis, cos theta given.

    dim >= 2: 1/2 I_{sin^2 theta}((dim - 1)/2, 1/2) for theta <= pi/2, 1 minus that of
    pi - theta beyond; dim = 1: the "sphere" is two points, 1/2 unless theta >= pi."""
    c = np.clip(np.asarray(cos_half_angle, dtype=np.float64), -1.0, 1.0)
    if dim == 1:
        return np.where(c <= -1.0, 1.0, 0.5)
    s2 = np.clip(1.0 - c * c, 0.0, 1.0)
    half = 0.5 * betainc(0.5 * (dim - 1), 0.5, s2)
    return np.where(c >= 0.0, half, 1.0 - half)


def ball_hit_probability(mix: BallMixture, n: int, r: float, distance) -> np.ndarray:
    """Probability that one of n draws of ``mix`` lands in a ball of radius r whose centre
    lies at ``distance`` (array) from the origin (the ball inside the domain)."""
    d = mix.dim
    R = mix.radius
    n_u, n_l = mix.split(int(n))
    s = np.atleast_1d(np.asarray(distance, dtype=np.float64))
    q_u = min((r / R) ** d, 1.0)
    lo, hi = R * 10.0 ** -mix.decades, R
    L = mix.decades * math.log(10.0)
    # quadrature of rho(t) sigma(t) over the shell the sphere |x| = t meets the ball in
    # (rho(t) dt = d(ln t) / L: a midpoint rule in ln t), vectorised over the distances
    u = (np.arange(160) + 0.5) / 160
    inner = np.where(s < r, np.minimum(r - s, hi), 0.0)  # spheres |x| = t <= r - s lie inside the ball
    q_l = np.where(inner > lo, np.log(np.maximum(inner, lo) / lo) / L, 0.0)
    a = np.maximum(np.maximum(np.abs(s - r), lo), inner)
    b = np.minimum(s + r, hi)
    ok = b > a
    a_, b_ = np.where(ok, a, 1.0), np.where(ok, b, 2.0)
    t = a_[:, None] * (b_ / a_)[:, None] ** u[None, :]
    S = s[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        cos = np.where(S > 0, (t * t + S * S - r * r) / (2.0 * t * np.where(S > 0, S, 1.0)), -1.0)
    if d == 1:
        frac = 0.5 * ((np.abs(t - S) <= r).astype(float) + (t + S <= r).astype(float))
    else:
        frac = cap_fraction(d, cos)
    q_l = np.minimum(q_l + np.where(ok, np.mean(frac, axis=1) * np.log(b_ / a_) / L, 0.0), 1.0)
    with np.errstate(divide="ignore"):
        log_miss = n_u * math.log1p(-q_u) if q_u < 1 else -math.inf
        log_miss = log_miss + n_l * np.log1p(-np.minimum(q_l, 1.0 - 1e-300))
    return 1.0 - np.exp(log_miss)


@functools.lru_cache(maxsize=256)
def _ball_radius_95(dim: int, radius: float, decades: float, n: int, distance: float) -> float | None:
    return ball_radius_95(BallMixture(dim, radius, decades), n, distance, cached=False)


def ball_radius_95(mix: BallMixture, n: int, distance: float, cached: bool = True) -> float | None:
    """The smallest r such that every ball of radius r inside the domain with its centre
    within ``distance`` of the origin is hit with probability >= 95 % (None when even a
    ball of half the domain's radius is not)."""
    if cached:
        return _ball_radius_95(mix.dim, mix.radius, mix.decades, int(n), float(distance))
    R = mix.radius

    def worst(r):
        top = min(distance, R - r)
        if top < 0:
            return 0.0
        grid = np.linspace(0.0, top, 16)
        return float(np.min(ball_hit_probability(mix, n, r, grid)))

    lo, hi = R * 1e-9, 0.5 * R
    if worst(hi) < CONFIDENCE:
        return None
    if worst(lo) >= CONFIDENCE:
        return lo
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        if worst(mid) >= CONFIDENCE:
            hi = mid
        else:
            lo = mid
        if hi / lo < 1.02:
            break
    return float(hi)


def cone_half_angle_95(dim: int, n: int) -> float | None:
    """Half-angle (rad) of the narrowest cone of directions about any axis that one of n
    uniformly directed draws enters with probability >= 95 % (None for dim 1 or n = 0)."""
    if dim < 2 or n <= 0:
        return None
    p = fraction_95(n)
    lo, hi = 0.0, math.pi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if float(cap_fraction(dim, math.cos(mid))) >= p:
            hi = mid
        else:
            lo = mid
    return float(hi)


def _ball_volume(dim: int, r: float) -> float:
    return float(math.exp(0.5 * dim * math.log(math.pi) - gammaln(0.5 * dim + 1.0)) * r ** dim)


def _mean_abs_cos(dim: int) -> float:
    """E|cos| between a uniform direction in R^dim and a fixed axis."""
    return float(math.exp(gammaln(0.5 * dim) - gammaln(0.5 * (dim + 1))) / math.sqrt(math.pi))


def surface_area_95(dim: int, radius: float, n_uniform: int, mean_length: float) -> float:
    """Area of the smallest surface inside the ball of ``radius`` that one of
    ``n_uniform`` uniformly placed segments (uniform direction, mean length
    ``mean_length``) crosses with probability >= 95 % (Crofton estimate)."""
    p = fraction_95(n_uniform)
    return float(p * _ball_volume(dim, radius) / (mean_length * _mean_abs_cos(dim)))


def _sphere_radius_of_area(dim: int, area: float) -> float | None:
    if dim < 2:
        return None
    unit = dim * _ball_volume(dim, 1.0)  # area of the unit sphere S^(dim-1)
    return float((area / unit) ** (1.0 / (dim - 1)))


def _length(x: float, unit: str) -> str:
    if unit == "m":
        if x < 1e-3:
            return f"{x * 1e6:.3g} um"
        if x < 1.0:
            return f"{x * 100:.3g} cm"
    return f"{x:.3g} {unit}"


def position_coverage(mix: BallMixture, n: int, unit: str = "m", what: str = "positions",
                      distances: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0), origin: str | None = None) -> dict:
    """Coverage of n draws of ``mix``: the volume fraction and the ball radii r(D) for D
    the given fractions of the domain's radius (see the module docstring)."""
    n_u, n_l = mix.split(int(n))
    p = fraction_95(n_u)
    origin = origin or ("the goal" if unit == "m" else "0")
    balls = []
    for f in distances:
        D = f * mix.radius
        balls.append({"within": D, "radius": ball_radius_95(mix, n, D)})
    parts = []
    for b in balls:
        if b["radius"] is not None:
            where = "anywhere" if b["within"] >= mix.radius else f"centred within {_length(b['within'], unit)} of {origin}"
            parts.append(f"{_length(b['radius'], unit)} {where}")
    ball_text = ("a ball of radius >= " + ", or >= ".join(parts)) if parts else "a ball of half the domain's radius"
    lo = mix.radius * 10.0 ** -mix.decades
    statement = (f"{what}: {int(n)} samples ({n_u} uniform in |.| <= {_length(mix.radius, unit)}, {n_l} with log-uniform "
                 f"radius in [{_length(lo, unit)}, {_length(mix.radius, unit)}], uniform directions); a violation "
                 f"region is hit with probability >= 95 % if it occupies >= {p:.2g} of the domain's volume, or "
                 f"contains {ball_text}")
    out = mix.to_dict(n, unit)
    out.update({"what": what, "volume_fraction_95": p, "balls_95": balls, "statement": statement})
    return out


def direction_coverage(dim: int, n: int) -> dict:
    """Coverage of n uniformly directed draws: the narrowest cone of directions hit."""
    theta = cone_half_angle_95(dim, n)
    statement = ("" if theta is None else
                 f"directions: any cone of half-angle >= {math.degrees(theta):.3g} deg is hit with probability >= 95 %")
    return {"samples": int(n), "cone_half_angle_95_rad": theta,
            "cone_half_angle_95_deg": None if theta is None else math.degrees(theta), "statement": statement}


def segment_coverage(mix: BallMixture, n: int, mean_length: float, length_range: tuple[float, float],
                     unit: str = "m") -> dict:
    """Coverage of n segments with starts drawn from ``mix``: the start positions'
    coverage and the smallest jump surface crossed (see the module docstring)."""
    n_u, _ = mix.split(int(n))
    pos = position_coverage(mix, n, unit, what="segment starts")
    area = surface_area_95(mix.dim, mix.radius, n_u, mean_length)
    r = _sphere_radius_of_area(mix.dim, area)
    shape = "" if r is None else f" (a sphere of radius >= {_length(r, unit)})"
    head = (f"segments: {int(n)} ({n_u} with uniform starts in |x| <= {_length(mix.radius, unit)}, {n - n_u} "
            f"log-radial), uniform directions, lengths log-uniform in [{_length(length_range[0], unit)}, "
            f"{_length(length_range[1], unit)}] (mean {_length(mean_length, unit)}); ")
    if mix.dim == 1:  # the "surface" is a point: one uniform segment covers it with probability E[delta] / 2R
        q = min(mean_length / (2.0 * mix.radius), 1.0)
        hit = 1.0 - (1.0 - q) ** n_u
        statement = head + f"a gradient jump at any one point is crossed with probability >= {100 * hit:.4g} %"
    else:
        statement = head + (f"a gradient jump across a surface of area >= {area:.3g} {unit}^{mix.dim - 1}{shape} is "
                            f"crossed with probability >= 95 %")
    return {"segments": int(n), "mean_length": mean_length, "length_range": list(length_range),
            "surface_area_95": area, "sphere_radius_95": r, "starts": pos, "statement": statement}


def join_statements(*parts: str) -> str:
    return "; ".join(p for p in parts if p)
