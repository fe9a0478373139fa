"""The ``es-impedance`` command.

    es-impedance new --dim 3 --icnn 24 24 --damping 12 12 [--bias] [--seed 0] --out P.safetensors
    es-impedance show P.safetensors

``new`` writes a freshly initialised policy; ``show`` prints a checkpoint's
architecture, parameter layout and centring. To certify a checkpoint use
``python -m verify P.safetensors`` (the verification layer is a separate package).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .exceptions import ESImpedanceError


def _new(args) -> int:
    from .io import save_policy
    from .policy import ESPolicy

    pi = ESPolicy(
        args.dim, tuple(args.icnn), tuple(args.damping), icnn_bias=args.bias, seed=args.seed,
        smoothing=args.smoothing,
    )
    save_policy(pi, args.out)
    print(f"wrote {args.out}: {pi}")
    return 0


def _show(args) -> int:
    from .io import load_policy

    pi = load_policy(args.checkpoint)
    print(pi)
    print(json.dumps(pi.config(), indent=2))
    c = pi.centering
    print(f"centering: {c.status} offset={np.round(c.offset, 6).tolist()} Psi(offset)={c.value:.3e}")
    print(f"stiffness S = {np.round(pi.stiffness, 6).tolist()}")
    print("parameter layout:")
    for row in pi.parameter_table():
        print(f"  {row['name']:<20} {str(tuple(row['shape'])):<12} [{row['start']}, {row['stop']})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="es-impedance", description="Energy-shaping impedance policies")
    sub = ap.add_subparsers(dest="command", required=True)
    new = sub.add_parser("new", help="write a freshly initialised ESPolicy")
    new.add_argument("--dim", type=int, required=True)
    new.add_argument("--icnn", type=int, nargs="+", default=[16, 16], help="ICNN hidden widths")
    new.add_argument("--damping", type=int, nargs="+", default=[8, 8], help="damping MLP hidden widths")
    new.add_argument("--bias", action="store_true", help="ICNN with biases (re-centred by cvxpy)")
    new.add_argument("--smoothing", type=float, default=0.01)
    new.add_argument("--seed", type=int, default=0)
    new.add_argument("--out", required=True)
    new.set_defaults(func=_new)
    show = sub.add_parser("show", help="describe a policy checkpoint")
    show.add_argument("checkpoint")
    show.set_defaults(func=_show)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ESImpedanceError, ValueError, OSError) as exc:
        print(f"es-impedance: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
