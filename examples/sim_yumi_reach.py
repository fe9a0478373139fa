"""Cartesian ES impedance on the simulated YuMi right arm, with a passive contact.

    python examples/sim_yumi_reach.py [--out out/yumi_reach] [--policy CHECKPOINT] [--rate 1000]

The YuMi run of ``examples/sim_reach.py`` (``--robot yumi_right``; see it for the scene):
writes OUT/yumi_reach.png and prints both certificates; exits 1 when one fails.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import sys


def _sim_reach():
    spec = importlib.util.spec_from_file_location("sim_reach", os.path.join(os.path.dirname(__file__), "sim_reach.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    out = argv[argv.index("--out") + 1] if "--out" in argv else "out/yumi_reach"
    if "--out" not in argv:
        argv += ["--out", out]
    code = _sim_reach().main(["--robot", "yumi_right", *argv])
    shutil.copyfile(os.path.join(out, "yumi_right_reach.png"), os.path.join(out, "yumi_reach.png"))
    return code


if __name__ == "__main__":
    sys.exit(main())
