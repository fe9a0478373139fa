"""The ``es-impedance`` command.

    es-impedance new --dim 3 --icnn 24 24 --damping 12 12 [--bias] [--seed 0] --out P.safetensors
    es-impedance show P.safetensors
    es-impedance train {block2d,peg} --seed S --iterations N --out DIR [--backend local|ray]
    es-impedance yumi --policy P.safetensors --arm right --robot-port 6512 [--loopback] [--force]

``new`` writes a freshly initialised policy; ``show`` prints a checkpoint's
architecture, parameter layout and centring; ``train`` runs (or resumes, when DIR holds
a run) CEM on a task with a progress bar, per-iteration CSV/JSON logs and the best and
final policies saved in DIR (see :mod:`es_impedance.learn.train`). To certify a checkpoint use
``python -m verify P.safetensors`` (the verification layer is a separate package).
``yumi`` runs a policy on a YuMi arm over ABB EGM in admittance mode, or against the
loopback robot (see :mod:`es_impedance.egm.app` and examples/yumi/README.md).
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


def _task_kwargs(args) -> dict:
    kw = {}
    if args.start is not None:
        if args.task != "block2d":
            raise ValueError("--start: only the block2d task has named starts; use --joint-noise for peg")
        parts = args.start.split(",")
        kw["start"] = args.start if len(parts) == 1 else [float(p) for p in parts]
    if args.joint_noise is not None:
        if args.task != "peg":
            raise ValueError("--joint-noise: only the peg task has initial joint noise")
        kw["initial_joint_noise"] = args.joint_noise
    return kw


class _ProgressBar:
    """One status line per iteration: a bar, the mean sample return, the best return and
    the success rates; rewritten in place on a terminal, one line each otherwise."""

    def __init__(self, label: str, stream=None, width: int = 24) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, row: dict, total: int) -> None:
        done = row["iteration"] + 1
        fill = int(round(self.width * done / total))
        bar = "#" * fill + "." * (self.width - fill)
        line = (
            f"{self.label} [{bar}] {done:>4}/{total}  R {row['mean_return']:9.1f}  best {row['best_return']:9.1f}  "
            f"success {row['success_rate']:.2f} (dist {row['success_distance_rate']:.2f})  "
            f"mean policy {'ok' if row['mean_policy_success'] else '--'}  {row['wall_s']:.2f} s/it"
        )
        if self.tty:
            self.stream.write("\r" + line + ("\n" if done == total else ""))
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _train(args) -> int:
    from .learn import CEMConfig, train
    from .learn.tasks import default_init_std

    cem = CEMConfig(
        num_samples=args.num_samples, num_elites=args.num_elites,
        init_std=default_init_std(args.task) if args.init_std is None else args.init_std,
        iterations=args.iterations, reject_initial_action=not args.no_reject, std_ddof=args.std_ddof,
        min_std=args.min_std,
    )
    bar = None if args.quiet else _ProgressBar(f"{args.task} seed {args.seed}")
    res = train(
        args.out, task=args.task, seed=args.seed, cem=cem, task_kwargs=_task_kwargs(args),
        backend=args.backend, num_workers=args.workers, progress=bar,
    )
    if res.resumed_from:
        print(f"resumed {args.out} at iteration {res.resumed_from}")
    f, b = res.final_evaluation, res.best_evaluation
    print(
        f"{args.task} seed {args.seed}: final mean return {f['return']:.1f} success {f['success']} "
        f"(distance criterion {f['success_distance']}, final distance {f['final_distance']:.4f} m); "
        f"best sample return {b['return']:.1f} success {b['success']}"
    )
    print(f"wrote {args.out}/final.safetensors, best.safetensors, log.csv, log.jsonl, summary.json")
    return 0


def _yumi(args) -> int:
    from .egm.app import run

    return run(args)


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
    tr = sub.add_parser("train", help="train an ES policy with CEM (resumes when --out holds a run)")
    tr.add_argument("task", choices=["block2d", "peg"])
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--iterations", type=int, default=100)
    tr.add_argument("--out", required=True, help="run directory (logs, state, policies)")
    tr.add_argument("--backend", choices=["local", "ray"], default="local")
    tr.add_argument("--workers", type=int, default=None, help="Ray actors (backend ray)")
    tr.add_argument("--num-samples", type=int, default=15)
    tr.add_argument("--num-elites", type=int, default=3)
    tr.add_argument("--init-std", type=float, default=None,
                    help="initial CEM std (default: block2d 0.25 as the authors' final code, peg 0.2 as the paper)")
    tr.add_argument("--std-ddof", type=int, choices=[0, 1], default=1,
                    help="elite std: 1 = unbiased (authors' code, default), 0 = maximum likelihood")
    tr.add_argument("--min-std", type=float, default=0.0, help="floor on the CEM std (0 = none, as the paper)")
    tr.add_argument("--no-reject", action="store_true", help="keep samples whose initial action exceeds the limits")
    tr.add_argument("--start", default=None, help="block2d start: default, upper_left, right, or X,Y in m")
    tr.add_argument("--joint-noise", type=float, default=None, help="peg: initial joint noise sigma (rad)")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=_train)
    from .egm.app import add_arguments as _yumi_arguments  # argparse only; imports nothing heavy

    yumi = sub.add_parser("yumi", help="run a policy on a YuMi arm over ABB EGM (or --loopback)")
    _yumi_arguments(yumi).set_defaults(func=_yumi)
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
