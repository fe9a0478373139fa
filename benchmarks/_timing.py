"""Small timing helpers for the benchmark scripts (median and p99 of repeated calls)."""

from __future__ import annotations

import time

import numpy as np


def time_call(fn, repeats: int = 2000, warmup: int = 50, inner: int = 1) -> dict:
    """Per-call seconds of ``fn()``: median, p99, mean over ``repeats`` samples, each the
    mean of ``inner`` back-to-back calls."""
    for _ in range(warmup):
        fn()
    samples = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        samples[i] = (clock() - t0) / inner
    return {
        "median": float(np.median(samples)),
        "p99": float(np.percentile(samples, 99)),
        "mean": float(samples.mean()),
    }


def us(seconds: float) -> str:
    return f"{seconds * 1e6:9.1f} us"
