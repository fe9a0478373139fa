"""``python -m verify CHECKPOINT [--json OUT] [--robot yumi_right [--rate 1000]]``: load a
saved policy, certify it, print the certificate. With ``--robot`` the policy (dim 3) also
drives the Cartesian ES controller on that arm and the controller checks
(:func:`verify.controller.certify_controller`) join the same certificate.

Exit status: 0 every check passed; 1 a check failed; 2 bad arguments or a file that
cannot be read (missing, malformed, truncated, mismatched) or written.
"""

from __future__ import annotations

import argparse
import json
import sys

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m verify",
        description="Certify a saved energy-shaping policy (.safetensors from es.save_policy).",
        epilog="exit status: 0 all checks passed, 1 a check failed, 2 bad arguments or file",
    )
    p.add_argument("checkpoint", help="policy file written by es_impedance.save_policy")
    p.add_argument("--json", metavar="OUT", help="also write the certificate as JSON to OUT")
    p.add_argument("--seed", type=int, default=0, help="seed of the hypothesis searches (default 0)")
    p.add_argument("--budget", choices=("quick", "default", "thorough"), default="default",
                   help="examples per check (default: default)")
    p.add_argument("--thorough", action="store_true", help="same as --budget thorough")
    p.add_argument("--length-scale", type=float, default=1.0, help="length unit of the states (default 1.0)")
    p.add_argument("--velocity-scale", type=float, default=1.0, help="velocity unit (default 1.0)")
    p.add_argument("--verbose", action="store_true", help="print every check's message")
    p.add_argument("--robot", default=None,
                   help="also certify the Cartesian controller with this policy on this arm (yumi_right, yumi_left, "
                        "panda, panda_hand, or a URDF / MJCF path)")
    p.add_argument("--rate", type=float, default=1000.0,
                   help="controller sample rate in Hz for --robot (default 1000; 250 for EGM)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import es_impedance as es

    from .certificate import certify

    try:
        policy = es.load_policy(args.checkpoint)
    except (OSError, ValueError, ImportError) as exc:  # PolicyFileError is a ValueError
        print(f"error: cannot load policy {args.checkpoint!r}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except es.ESImpedanceError as exc:
        print(f"error: cannot use policy {args.checkpoint!r}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        cert = certify(
            policy, seed=args.seed, budget="thorough" if args.thorough else args.budget,
            length_scale=args.length_scale, velocity_scale=args.velocity_scale,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"checkpoint: {args.checkpoint}")
    print(cert.format(verbose=args.verbose))
    report, ok = cert.to_dict(), cert.ok
    if args.robot:
        from .controller import add_controller_section

        try:
            ccert = add_controller_section(report, policy, robot=args.robot, rate=args.rate, seed=args.seed)
        except ValueError as exc:  # dim != 3, unknown robot, bad rate
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(ccert.format(verbose=args.verbose))
        ok = report["ok"]
    if args.json:
        try:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(json.dumps(report, indent=2) if args.robot else cert.to_json())
                fh.write("\n")
        except OSError as exc:
            print(f"error: cannot write {args.json!r}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"certificate written to {args.json}")
    return EXIT_OK if ok else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
