"""The ``es-impedance`` command.

    es-impedance new --dim 3 --icnn 24 24 --damping 12 12 [--bias] [--stiffness K] [--d-min D] [--seed 0] --out P.safetensors
    es-impedance new --dim 3 --stiffness K (--damping-ratio Z (--mass M | --robot NAME) | --damping-coefficient D) --out P.safetensors
    es-impedance show P.safetensors
    es-impedance train {block2d,peg,...} --seed S --iterations N --out DIR [--optimizer cem] [--backend local|ray]
        [--starts K --start-noise SIGMA | --paper] [--start default,upper_left,right] [--threads 2]
        [--reward-distance euclidean|geodesic] [--start-score mean|worst|successes --success-bonus B]
        [--restarts R --screen-iterations N]
    es-impedance eval DIR [--starts K --start-noise S] [--video out.mp4] [--plot out.png]
    es-impedance yumi --policy P.safetensors --arm right --robot-port 6512 [--loopback] [--force]
    es-impedance fit-demos --lasa SHAPE|all --out DIR  |  --csv FILE [FILE ...] --out DIR

``new`` writes a freshly initialised policy (with --damping-ratio or --damping-coefficient
the classical spring-damper u = -K x - D v, :meth:`ESPolicy.from_impedance`); ``show`` prints a checkpoint's
architecture, parameter layout and centring; ``train`` runs (or resumes, when DIR holds
a run) a registered optimiser (CEM by default) on a registered task with a progress bar,
per-iteration CSV/JSON logs and the best and final policies saved in DIR (see
:mod:`es_impedance.learn.train`); the tasks' and optimisers' own options come from their
registries (:mod:`es_impedance.envs.registration`, :mod:`es_impedance.learn.optimizers`), and
the modules named in ``$ES_IMPEDANCE_PLUGINS`` add more. To certify a checkpoint use
``python -m verify P.safetensors`` (the verification layer is a separate package).
``yumi`` runs a policy on a YuMi arm over ABB EGM in admittance mode, or against the
loopback robot (see :mod:`es_impedance.egm.app` and examples/yumi/README.md).
``fit-demos`` fits an ES policy to demonstrations (LASA shapes or CSV recordings) and
writes it with its certificate (``python -m verify`` in its own process), a figure and
summary.json (see :mod:`es_impedance.learn.cli_fit_demos`).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .exceptions import ESImpedanceError, command_line_warnings


def _check_output_file(path: str, option: str) -> None:
    """Refuse an output path whose folder does not exist or that names a folder, before
    anything is computed or written (nothing creates missing parent folders)."""
    from pathlib import Path

    p = Path(path)
    if str(path) == "" or p.is_dir():
        raise ValueError(f"{option}: expected a file path, got {path!r} (a folder)" if str(path) else
                         f"{option}: expected a file path, got ''")
    if not p.parent.is_dir():
        raise ValueError(f"{option}: the folder {str(p.parent)!r} does not exist (it is not created)")


def _new(args) -> int:
    from .policy.files import save_policy
    from .policy.es_policy import ESPolicy

    _check_output_file(args.out, "--out")
    if args.damping_ratio is not None or args.damping_coefficient is not None:
        return _new_impedance(args)
    if args.mass is not None or args.robot is not None:
        raise ValueError("--mass/--robot: only used with --damping-ratio")
    lo, hi = args.stiffness_bounds
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 < lo < hi):
        raise ValueError(f"--stiffness-bounds: expected finite 0 < LO < HI (N/m), got {lo!r} {hi!r}")
    stiffness = args.stiffness
    if stiffness is None:
        stiffness = [float(np.clip(0.1, lo, hi))]  # the constructor's default within the bounds
    if len(stiffness) not in (1, args.dim):
        raise ValueError(f"--stiffness: expected 1 or --dim = {args.dim} values (N/m), got {len(stiffness)}")
    for k in stiffness:
        if not (np.isfinite(k) and lo <= k <= hi):
            raise ValueError(f"--stiffness: expected values in --stiffness-bounds [{lo:g}, {hi:g}] N/m, got {k!r} "
                             f"(widen --stiffness-bounds to learn around it)")
    d_min = 1e-3 if args.d_min is None else args.d_min
    if not (np.isfinite(d_min) and d_min > 0):
        raise ValueError(f"--d-min: expected a finite damping floor > 0 (N s/m), got {d_min!r}")
    pi = ESPolicy(
        args.dim, tuple(args.icnn), tuple(args.damping), icnn_bias=args.bias, seed=args.seed,
        smoothing=args.smoothing, eta_init=stiffness[0] if len(stiffness) == 1 else stiffness,
        eta_bounds=(lo, hi), d_min=d_min,
    )
    save_policy(pi, args.out)
    print(f"wrote {args.out}: {pi}")
    return 0


def _one_or_per_axis(values, option: str, dim: int):
    if values is None:
        return None
    if len(values) not in (1, dim):
        raise ValueError(f"{option}: expected 1 or --dim = {dim} values, got {len(values)}")
    return values[0] if len(values) == 1 else list(values)


def _new_impedance(args) -> int:
    """``new --stiffness K (--damping-ratio Z (--mass M | --robot NAME) | --damping-coefficient D)``:
    ESPolicy.from_impedance (the classical spring-damper, exactly, learnable from there)."""
    from .policy.files import save_policy
    from .policy.es_policy import ESPolicy

    if args.damping_ratio is not None and args.damping_coefficient is not None:
        raise ValueError("--damping-ratio, --damping-coefficient: expected one of them, got both")
    if args.stiffness is None:
        raise ValueError("--stiffness: the spring-damper needs its stiffness K (N/m)")
    if args.bias:
        raise ValueError("--bias: the spring-damper policy has no ICNN biases")
    bounds = tuple(args.stiffness_bounds) if args.stiffness_bounds_given else None
    K = _one_or_per_axis(args.stiffness, "--stiffness", args.dim)
    kw = dict(dim=args.dim, icnn_hidden=tuple(args.icnn), damping_hidden=tuple(args.damping), seed=args.seed,
              smoothing=args.smoothing, stiffness_bounds=bounds, d_min=args.d_min)
    if args.coupled and args.robot is None:
        raise ValueError("--coupled: only used with --damping-ratio and --robot (the arm's inertia couples the axes)")
    advice = ""
    if args.damping_coefficient is not None:
        if args.mass is not None or args.robot is not None:
            raise ValueError("--mass/--robot: only used with --damping-ratio (--damping-coefficient is given)")
        pi = ESPolicy.from_impedance(K, damping=_one_or_per_axis(args.damping_coefficient, "--damping-coefficient",
                                                                  args.dim), **kw)
    else:
        zeta = _one_or_per_axis(args.damping_ratio, "--damping-ratio", args.dim)
        if (args.mass is None) == (args.robot is None):
            raise ValueError("--mass, --robot: --damping-ratio needs exactly one of them (the moving mass in kg, or "
                             "the arm whose translational Cartesian inertia at home gives it)")
        if args.robot is not None:
            from .control.impedance import damping_for_ratio, rotational_stiffness_for
            from .robots import load_robot

            if args.dim != 3:
                raise ValueError(f"--robot: the arm's tool position has 3 coordinates; expected --dim 3, got {args.dim}")
            robot = load_robot(args.robot)
            damping = damping_for_ratio(robot, K, zeta, coupled=args.coupled)
            pi = ESPolicy.from_impedance(K, damping=damping, **kw)
            advice = (f"; the damping ratio assumes the rotation held: run the controller with rot_stiffness >= "
                      f"{rotational_stiffness_for(robot, K):.4g} N m/rad (rotational_stiffness_for, separation 3)")
        else:
            pi = ESPolicy.from_impedance(K, damping_ratio=zeta, mass=_one_or_per_axis(args.mass, "--mass", args.dim),
                                         **kw)
    save_policy(pi, args.out)
    D = pi.damping(np.zeros(pi.dim))
    if np.count_nonzero(D - np.diag(np.diag(D))) == 0:
        D = np.diag(D)
    print(f"wrote {args.out}: {pi}; u = -K x - D v with K = {np.round(pi.stiffness, 6).tolist()} N/m, "
          f"D = {np.round(D, 6).tolist()} N s/m{advice}")
    return 0


class _Given(argparse.Action):
    """Store the values and record that the option was given (its default is not a choice)."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        setattr(namespace, self.dest + "_given", True)


def _show(args) -> int:
    from .policy.files import load_policy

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


def _yumi(args) -> int:
    from .egm.app import run

    return run(args)


class _DefaultsFormatter(argparse.HelpFormatter):
    """Help that states every option's default (also options without a help text)."""

    def _get_help_string(self, action) -> str:
        text = action.help or ""
        d = action.default
        if "%(default)" in text or not action.option_strings or d is None or d is False or d is argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)".strip()


def build_parser() -> argparse.ArgumentParser:
    from .envs.registration import PLUGINS_VARIABLE
    from .learn.cli_eval import add_eval_arguments, eval_command
    from .learn.cli_train import add_train_arguments, train_command
    from .learn.cli_fit_demos import add_fit_demos_arguments, fit_demos_command

    ap = argparse.ArgumentParser(allow_abbrev=False, prog="es-impedance", description="Energy-shaping impedance policies")
    sub = ap.add_subparsers(dest="command", required=True)
    new = sub.add_parser(
        "new", allow_abbrev=False, help="write a freshly initialised ESPolicy", formatter_class=_DefaultsFormatter,
        description="Write a freshly initialised energy-shaping policy u = -S x - grad Psi(x) - D(v) v "
                    "(es_impedance.ESPolicy) to --out: the quadratic spring S = diag(--stiffness), learnable within "
                    "--stiffness-bounds; the damping D(v) >= --d-min; the ICNN potential Psi of --icnn widths. With "
                    "--damping-ratio (and --mass or --robot) or --damping-coefficient: the classical spring-damper "
                    "u = -K x - D v exactly (ESPolicy.from_impedance), learnable from there.",
    )
    new.add_argument("--dim", type=int, required=True, help="coordinates of x (2 for the block, 3 for a tool position)")
    new.add_argument("--icnn", type=int, nargs="+", default=[16, 16], help="ICNN hidden widths")
    new.add_argument("--damping", type=int, nargs="+", default=[8, 8], help="damping MLP hidden widths")
    new.add_argument("--bias", action="store_true", help="ICNN with biases (re-centred by cvxpy)")
    new.add_argument("--stiffness", type=float, nargs="+", default=None, metavar="K",
                     help="initial spring stiffness S (N/m; 1 value or --dim values; ESPolicy's eta_init), inside "
                          "--stiffness-bounds (default 0.1, the paper's)")
    new.add_argument("--stiffness-bounds", type=float, nargs=2, default=[1e-3, 5.0], metavar=("LO", "HI"),
                     action=_Given,
                     help="the clamp of S during learning (N/m, 0 < LO < HI; ESPolicy's eta_bounds; with "
                          "--damping-ratio/--damping-coefficient default [min K / 10, 10 max K])")
    new.add_argument("--d-min", type=float, default=None,
                     help="floor of the damping's eigenvalues (N s/m, > 0; ESPolicy's d_min; default 1e-3, with "
                          "--damping-ratio/--damping-coefficient min D - eps^2)")
    new.add_argument("--damping-ratio", type=float, nargs="+", default=None, metavar="Z",
                     help="write the classical spring-damper u = -K x - D v (ESPolicy.from_impedance) with "
                          "D = 2 Z sqrt(K m) per axis (1 = critically damped); needs --mass or --robot")
    new.add_argument("--damping-coefficient", type=float, nargs="+", default=None, metavar="D",
                     help="write the classical spring-damper u = -K x - D v with this damping (N s/m, 1 or --dim "
                          "values; --damping is the damping MLP's widths)")
    new.add_argument("--mass", type=float, nargs="+", default=None, metavar="M",
                     help="the moving mass m (kg, 1 or --dim values) of --damping-ratio")
    new.add_argument("--robot", default=None,
                     help="take m of --damping-ratio from this arm's translational Cartesian inertia at home (the "
                          "diagonal of Lambda = (J M^-1 J^T)^-1, translational block): a built-in name or a model / "
                          "robot spec file")
    new.add_argument("--coupled", action="store_true",
                     help="with --damping-ratio --robot: the modal damping of the full translational inertia (a "
                          "3 x 3 D giving every mode the ratio; damping_for_ratio(..., coupled=True)) instead of "
                          "per axis")
    new.add_argument("--smoothing", type=float, default=0.01, help="width d of the ICNN's smooth ReLU (> 0)")
    new.add_argument("--seed", type=int, default=0, help="seed of the initialisation")
    new.add_argument("--out", required=True, help="the policy file to write (.safetensors; its folder must exist)")
    new.set_defaults(func=_new, stiffness_bounds_given=False)
    show = sub.add_parser("show", allow_abbrev=False, help="describe a policy checkpoint")
    show.add_argument("checkpoint")
    show.set_defaults(func=_show)
    tr = sub.add_parser(
        "train", allow_abbrev=False, help="train an ES policy (CEM by default; resumes when --out holds a run)",
        formatter_class=_DefaultsFormatter,
        description="Train (or resume) an energy-shaping policy with a registered optimiser (--optimizer; CEM by "
                    "default). Every argument is checked before anything is written into --out; a directory that is "
                    "neither empty nor a run is refused, and so is a run of other settings. Ctrl-C stops the run "
                    "(exit 130) with every completed iteration saved: run the same command to resume. Tasks and "
                    f"optimisers of plugins: the modules named in ${PLUGINS_VARIABLE}.",
    )
    add_train_arguments(tr)
    tr.set_defaults(func=train_command)
    ev = sub.add_parser(
        "eval", allow_abbrev=False, help="evaluate a training run on fresh starts; optional video and plot",
        formatter_class=_DefaultsFormatter,
        description="Play a run's checkpoint from fresh starts through the gymnasium API and report the success "
                    "rate, insertion depth and return; optionally write a video of the first episodes (MP4 with "
                    "imageio-ffmpeg, else GIF; offscreen MuJoCo, MUJOCO_GL=egl is chosen when there is no "
                    "display) and the potential/trajectory plot with the learning curve.",
    )
    add_eval_arguments(ev)
    ev.set_defaults(func=eval_command)
    fd = sub.add_parser(
        "fit-demos", allow_abbrev=False, help="fit an ES policy to demonstrations (LASA shapes or your CSV recordings)",
        formatter_class=_DefaultsFormatter,
        description="Fit an energy-shaping policy to demonstrated trajectories (es_impedance.learn.demonstrations) "
                    "and write the policy, its certificate, a figure and summary.json into --out. Every argument "
                    "and input file is checked before anything is written.",
    )
    add_fit_demos_arguments(fd)
    fd.set_defaults(func=fit_demos_command)
    from .egm.app import add_arguments as _yumi_arguments  # argparse only; imports nothing heavy

    yumi = sub.add_parser("yumi", allow_abbrev=False, help="run a policy on a YuMi arm over ABB EGM (or --loopback)")
    _yumi_arguments(yumi).set_defaults(func=_yumi)
    return ap


def main(argv=None) -> int:
    from .envs.render import ensure_headless_gl

    ensure_headless_gl()  # MUJOCO_GL=egl without a display, before anything imports mujoco
    try:
        parser = build_parser()  # reads the task and optimiser registries (and imports the plugins)
    except ESImpedanceError as exc:
        print(f"es-impedance: error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        with command_line_warnings():
            return args.func(args)
    except (ESImpedanceError, ValueError, OSError) as exc:
        print(f"es-impedance: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
