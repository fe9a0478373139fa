"""``python -m verify CHECKPOINT [--json OUT] [--robot ARM [--tool-frame FRAME] [--home Q1 .. Qn]
[--armature A [..]] [--rate HZ] | --spec SPEC.json] [--workspace M] [--max-speed M_PER_S]
[--require-proof] [--quiet]``: load a saved policy, certify it,
print the certificate (stdout; one progress line per check as it starts and ends on
stderr, unless ``--quiet``). With ``--robot`` (or ``--spec``, a ControllerSpec JSON: what will
run) the policy (dim 3) also drives the Cartesian ES controller and the controller checks
join the same certificate (one JSON; ``verify.Certificate.from_dict`` reads it back).
``--tool-frame``, ``--home`` and ``--armature`` are ``load_robot``'s overrides for the
``--robot`` arm (a URDF from a vendor carries no rotor armature).

Every argument is validated before any check runs (robot name, policy dimension against
the robot, rate, scales, domain, output path).

``--require-proof`` applies to the policy's conditions: each must be PROVED (from the
structure), not only searched. The controller section (``--robot``/``--spec``) is always
searched and simulated (MuJoCo ledgers, the rate scan): with ``--require-proof`` it must
pass, as without.

Exit status: 0 every condition passed (with ``--require-proof``: and every policy condition
proved); 1 a condition failed (or, with ``--require-proof``, a policy condition passed only
by search); 2 bad
arguments or a file that cannot be read (missing, malformed, truncated, mismatched) or
written (one line on stderr).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _BadInput(Exception):
    pass


def _positive(label: str, unit: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label}: expected a number ({unit}), got {text!r}") from None
        if not (math.isfinite(v) and v > 0) or v > 1e12:
            raise argparse.ArgumentTypeError(f"{label}: expected a finite number in (0, 1e12] ({unit}), got {text!r}")
        return v
    return parse


def _finite(label: str, unit: str, nonneg: bool = False):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{label}: expected a number ({unit}), got {text!r}") from None
        if not math.isfinite(v) or (nonneg and v < 0):
            raise argparse.ArgumentTypeError(
                f"{label}: expected a finite number{' >= 0' if nonneg else ''} ({unit}), got {text!r}")
        return v
    return parse


def robot_overrides(args) -> dict:
    """The load_robot overrides (tool_frame, home, armature) the command line gives; one
    --armature value stands for every joint."""
    out = {}
    if getattr(args, "tool_frame", None) is not None:
        out["tool_frame"] = args.tool_frame
    if getattr(args, "home", None) is not None:
        out["home"] = tuple(args.home)
    if getattr(args, "armature", None) is not None:
        out["armature"] = args.armature[0] if len(args.armature) == 1 else tuple(args.armature)
    return out


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed: expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"--seed: expected an integer >= 0, got {text!r}")
    return v


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        print(f"error: {message} (usage: {self.prog} CHECKPOINT [options]; see --help)", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m verify", allow_abbrev=False,
        description="Certify a saved energy-shaping policy (.safetensors from es.save_policy).",
        epilog="exit status: 0 all conditions passed (--require-proof: and every policy condition proved), 1 a "
               "condition failed (or a policy condition only searched with --require-proof), 2 bad arguments or file",
    )
    p.add_argument("checkpoint", help="policy file written by es_impedance.save_policy")
    p.add_argument("--json", metavar="OUT", help="also write the certificate as JSON to OUT")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the searches (default 0)")
    p.add_argument("--budget", choices=("quick", "default", "thorough"), default="default",
                   help="evaluations per check (default: default)")
    p.add_argument("--thorough", action="store_true", help="same as --budget thorough")
    p.add_argument("--length-scale", type=_positive("--length-scale", "m"), default=1.0,
                   help="length unit of the tolerances (default 1.0 m)")
    p.add_argument("--velocity-scale", type=_positive("--velocity-scale", "m/s"), default=1.0,
                   help="velocity unit (default 1.0 m/s)")
    p.add_argument("--workspace", type=_positive("--workspace", "m"), default=None,
                   help="searched error radius |x| <= W m (default 1.5, or the arm's reach with --robot/--spec)")
    p.add_argument("--max-speed", type=_positive("--max-speed", "m/s"), default=None,
                   help="searched speeds |v| <= V m/s (default 1e4)")
    p.add_argument("--require-proof", action="store_true",
                   help="exit 1 unless every policy condition is PROVED from its structure (not only searched); the "
                        "controller section (--robot/--spec) is always searched and simulated and must pass")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--verbose", action="store_true", help="print every check's message")
    p.add_argument("--robot", default=None,
                   help="also certify the Cartesian controller with this policy on this arm (yumi_right, yumi_left, "
                        "panda, panda_hand, or a URDF / MJCF / RobotSpec .json path)")
    p.add_argument("--spec", default=None, metavar="SPEC.json",
                   help="also certify the controller this ControllerSpec JSON describes (what will run)")
    p.add_argument("--tool-frame", default=None, metavar="FRAME",
                   help="with --robot: the tool frame (URDF link, MJCF body or site; default: the chain's leaf)")
    p.add_argument("--home", type=_finite("--home", "rad or m"), nargs="+", default=None, metavar="Q",
                   help="with --robot: the home posture, one value per arm joint (default: the loader's "
                        "non-singular default)")
    p.add_argument("--armature", type=_finite("--armature", "kg m^2", nonneg=True), nargs="+", default=None,
                   metavar="A", help="with --robot: rotor inertia added to diag(M), one value or one per joint "
                                     "(kg m^2; URDFs carry none)")
    p.add_argument("--rate", type=_positive("--rate", "Hz"), default=None,
                   help="controller sample rate in Hz (default 1000, or the spec's; `es-impedance yumi` runs its "
                        "controller at 500 Hz: 2 virtual-model substeps per 4 ms EGM period)")
    return p


def _check_writable(path: str) -> None:
    d = os.path.dirname(os.path.abspath(path)) or "."
    if os.path.isdir(path):
        raise _BadInput(f"--json: {path!r} is a directory")
    if not os.path.isdir(d):
        raise _BadInput(f"--json: the directory {d!r} does not exist")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise _BadInput(f"--json: {path!r} is not writable")
    if not os.access(d, os.W_OK):
        raise _BadInput(f"--json: the directory {d!r} is not writable")


def _prepare(args):
    """Validate everything before any check runs; returns (policy, sha, spec)."""
    import es_impedance as es

    if args.json:
        _check_writable(args.json)
    if args.robot and args.spec:
        raise _BadInput("--robot and --spec: give one (the spec names its robot)")
    if args.rate is not None and not (args.robot or args.spec):
        raise _BadInput("--rate: only used with --robot or --spec")
    overrides = robot_overrides(args)
    if overrides and not args.robot:
        raise _BadInput(f"{', '.join('--' + k.replace('_', '-') for k in overrides)}: only used with --robot "
                        "(a --spec file names its robot; put them in its RobotSpec)")
    spec = None
    if args.spec:
        try:
            with open(args.spec, "rb") as fh:  # bytes: from_json refuses non-UTF-8 text with one line
                spec = es.ControllerSpec.from_json(fh.read())
        except OSError as exc:
            raise _BadInput(f"--spec: cannot read {args.spec!r}: {exc}") from None
        except es.ESImpedanceError as exc:
            raise _BadInput(f"--spec: {exc}") from None
    elif args.robot:
        from es_impedance.robots import robot_names

        names = list(robot_names())
        if args.robot not in names and not os.path.exists(args.robot):
            raise _BadInput(f"--robot: unknown robot {args.robot!r}; known robots: {', '.join(names)}")
        robot = args.robot
        if overrides:  # the RobotSpec with them is what the controller spec (and the certificate) records
            from es_impedance.robots.loader import resolve_spec

            try:
                robot = resolve_spec(args.robot, **overrides)
            except es.ESImpedanceError as exc:
                raise _BadInput(f"--robot: {exc}") from None
        spec = es.ControllerSpec(robot=robot, rate=args.rate or 1000.0)
    if spec is not None and args.rate is not None and args.spec:
        import dataclasses

        spec = dataclasses.replace(spec, rate=args.rate)
    from es_impedance._files import file_sha256

    from . import registry

    try:  # the built-in checks and $VERIFY_PLUGINS, which may also register an activation the file names
        registry.load_checks()
    except ImportError as exc:
        raise _BadInput(f"{registry.PLUGINS_VARIABLE}: cannot import a plugin: {exc}") from None
    try:
        policy = es.load_policy(args.checkpoint)
        sha = file_sha256(args.checkpoint)
    except (OSError, ValueError, ImportError) as exc:  # PolicyFileError is a ValueError
        raise _BadInput(f"cannot load policy {args.checkpoint!r}: {exc}") from None
    except es.ESImpedanceError as exc:
        raise _BadInput(f"cannot use policy {args.checkpoint!r}: {exc}") from None
    robot_model = None
    if spec is not None:
        if policy.dim != 3:
            raise _BadInput(f"--robot/--spec: the Cartesian controller needs a translational policy with dim 3, "
                            f"got dim {policy.dim}")
        try:
            robot_model = spec.robot_model()
            spec.build(policy, robot=robot_model)  # goal reachable, settings valid
        except es.ESImpedanceError as exc:
            raise _BadInput(f"{'--spec' if args.spec else '--robot'}: {exc}") from None
    return policy, sha, spec, robot_model


def _progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from es_impedance.exceptions import command_line_warnings

    with command_line_warnings():
        return _run(args)


def _run(args) -> int:
    """The certification of ``main`` (its warnings shown as one line each)."""
    import es_impedance as es

    from .certificate import certify

    try:
        policy, sha, spec, robot_model = _prepare(args)
    except _BadInput as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    progress = None if args.quiet else _progress
    try:
        cert = certify(
            policy, seed=args.seed, budget="thorough" if args.thorough else args.budget,
            workspace=args.workspace, max_speed=args.max_speed, robot=robot_model,
            length_scale=args.length_scale, velocity_scale=args.velocity_scale, progress=progress,
        )
    except (ValueError, es.ESImpedanceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        cert.bind_policy_file(args.checkpoint)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if spec is not None:
        from .controller import certify_controller

        ccert = certify_controller(policy, spec=spec, seed=args.seed,
                                   budget="thorough" if args.thorough else args.budget, progress=progress)
        cert.attach_controller(ccert)
    print(f"checkpoint: {args.checkpoint} (sha256 {sha[:16]}...)")
    print(cert.format(verbose=args.verbose))
    if args.json:
        try:
            with open(args.json, "w", encoding="utf-8") as fh:
                fh.write(cert.to_json())
                fh.write("\n")
        except OSError as exc:
            print(f"error: cannot write {args.json!r}: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"certificate written to {args.json}")
    if not cert.ok:
        return EXIT_FAILED
    if args.require_proof and not cert.policy_proved:
        searched = [n for n, c in cert.checks.items() if c.kind == "condition" and c.status != "PROVED"]
        print(f"--require-proof: FAILED: policy condition(s) PASSED only by search, not PROVED: {', '.join(searched)}",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
