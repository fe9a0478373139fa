"""Write the synthetic recordings examples/demos/reach_{1,2,3}.csv (the README's
``es-impedance fit-demos --csv`` example): a planar reach (m) from three starts through a via
point to the goal (0.55, 0.05) m, two minimum-jerk segments blended smoothly, sampled at
100 Hz, with 0.3 mm Gaussian noise (numpy default_rng(2025)).

    python examples/demos/make_reaches.py
"""

from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GOAL = np.array([0.55, 0.05])
REACHES = [((0.30, 0.30), (0.38, 0.02)), ((0.34, 0.34), (0.41, 0.05)), ((0.28, 0.25), (0.36, -0.01))]


def min_jerk(p0, p1, s):
    return p0 + (p1 - p0) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]


def main() -> None:
    rng = np.random.default_rng(2025)
    for i, (start, via) in enumerate(REACHES, 1):
        duration = 1.6 + 0.1 * i
        t = np.arange(0, duration + 1e-9, 0.01)
        s = t / duration
        a = min_jerk(np.array(start), np.array(via), np.clip(s / 0.55, 0, 1))
        b = min_jerk(np.array(via), GOAL, np.clip((s - 0.45) / 0.55, 0, 1))
        w = np.clip((s - 0.45) / 0.1, 0, 1)[:, None]
        w = w * w * (3 - 2 * w)
        x = (1 - w) * a + w * b + 0.0003 * rng.standard_normal((len(t), 2))
        x[-1] = GOAL + 0.0003 * rng.standard_normal(2)
        lines = ["t,x,y"] + [f"{ti:.2f},{xi[0]:.5f},{xi[1]:.5f}" for ti, xi in zip(t, x)]
        (HERE / f"reach_{i}.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
