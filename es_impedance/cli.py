"""The ``es-impedance`` command.

    es-impedance new --dim 3 --icnn 24 24 --damping 12 12 [--bias] [--seed 0] --out P.safetensors
    es-impedance show P.safetensors
    es-impedance train {block2d,peg} --seed S --iterations N --out DIR [--backend local|ray]
        [--starts K --start-noise SIGMA | --paper] [--start default,upper_left,right] [--threads 2]
        [--reward-distance euclidean|geodesic] [--start-score mean|worst|successes --success-bonus B]
        [--restarts R --screen-iterations N]
    es-impedance eval DIR [--starts K --start-noise S] [--video out.mp4] [--plot out.png]
    es-impedance yumi --policy P.safetensors --arm right --robot-port 6512 [--loopback] [--force]
    es-impedance fit-demos --lasa SHAPE|all --out DIR  |  --csv FILE [FILE ...] --out DIR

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
import signal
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


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _task_kwargs(args) -> tuple[dict, int]:
    """(task_kwargs, K): the start distribution of a training run (robust by default,
    the paper's single nominal start with --paper; see es_impedance.learn.tasks)."""
    from .learn.tasks import task_spec

    spec = task_spec(args.task)
    kw = {}
    n_named = 1
    if args.start is not None:
        if args.task != "block2d":
            raise ValueError("--start: only the block2d task has named starts; use --start-noise for peg")
        parts = [p.strip() for p in args.start.split(",")]
        if len(parts) == 2 and all(_is_number(p) for p in parts):
            kw["start"] = [float(p) for p in parts]
        else:
            kw["start"] = args.start
            n_named = len(parts)
    if args.joint_noise is not None:
        if args.task != "peg":
            raise ValueError("--joint-noise: only the peg task has initial joint noise (use --start-noise)")
        if args.start_noise is not None:
            raise ValueError("--joint-noise: give either --joint-noise or --start-noise, not both")
        args.start_noise = args.joint_noise
    if getattr(args, "robot", None) is not None:
        if args.task != "peg":
            raise ValueError("--robot: only the peg task runs on an arm")
        kw["robot"] = args.robot
    if args.hole is not None:
        if args.task != "peg":
            raise ValueError("--hole: only the peg task has a hole")
        from .envs.peg_scene import hole_scene

        kw = hole_scene(kw, args.hole)
    if getattr(args, "reward_distance", None) is not None:
        if args.task != "block2d":
            raise ValueError("--reward-distance: only the block2d task has walls to go around")
        if args.paper and args.reward_distance != "euclidean":
            raise ValueError("--paper: the paper's reward uses the euclidean distance; drop --reward-distance")
        kw["reward_distance"] = args.reward_distance
    if args.starts is not None and args.starts < 1:
        raise ValueError(f"--starts: expected an integer >= 1, got {args.starts}")
    if args.start_noise is not None and not args.start_noise >= 0:
        raise ValueError(f"--start-noise: expected a number >= 0, got {args.start_noise}")
    if args.paper:
        if args.starts not in (None, 1) or args.start_noise not in (None, 0.0):
            raise ValueError("--paper: the paper's single-start setting takes no --starts/--start-noise")
        if n_named > 1:
            raise ValueError("--paper: the paper trains from one start; give --start a single start")
        return kw, 1
    noise = spec.robust_noise if args.start_noise is None else args.start_noise
    if noise:
        kw[spec.noise_field] = noise
    if args.starts is not None:
        K = args.starts
    elif noise:
        K = n_named * -(-spec.robust_starts // n_named)  # K >= robust_starts, a multiple of the named starts
    else:
        K = n_named  # exact starts: a repeated start scores the same episode again (identical CEM, K/n times the cost)
    return kw, K


def _validation_args(args, task_kwargs: dict) -> tuple[int, int, list]:
    """(V, every, scenes) of --validation, --validation-every, --validation-hole (task
    defaults; none with --paper)."""
    from .learn.tasks import task_spec

    spec = task_spec(args.task)
    if args.validation is not None and args.validation < 0:
        raise ValueError(f"--validation: expected an integer >= 0, got {args.validation}")
    if args.validation_every is not None and args.validation_every < 1:
        raise ValueError(f"--validation-every: expected an integer >= 1, got {args.validation_every}")
    if args.validation_hole is not None and args.task != "peg":
        raise ValueError("--validation-hole: only the peg task has a hole")
    V = (0 if args.paper else spec.robust_validation) if args.validation is None else args.validation
    every = spec.robust_validation_every if args.validation_every is None else args.validation_every
    holes = spec.robust_validation_holes if args.validation_hole is None else tuple(args.validation_hole)
    if not V:
        return 0, 1, []
    from .envs.peg_scene import hole_scene

    return V, every, [hole_scene(task_kwargs, h) for h in holes]


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class _ProgressBar:
    """One status line per iteration: a bar, the mean sample return, the best return, the
    success rates, seconds per iteration and the ETA (remaining iterations times the mean
    iteration time of this session); rewritten in place on a terminal, one line each
    otherwise. ``done`` is the number of completed iterations."""

    def __init__(self, label: str, stream=None, width: int = 24) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.done = 0
        self._wall = 0.0
        self._n = 0
        self.open_line = False

    def __call__(self, row: dict, total: int) -> None:
        done = self.done = row["iteration"] + 1
        self._wall += row["wall_s"]
        self._n += 1
        eta = self._wall / self._n * max(total - done, 0)
        fill = int(round(self.width * done / total))
        bar = "#" * fill + "." * (self.width - fill)
        label = self.label + (f" candidate r{row['candidate']}" if "candidate" in row else "")
        line = (
            f"{label} [{bar}] {done:>4}/{total}  R {row['mean_return']:9.1f}  best {row['best_return']:9.1f}  "
            f"success {row['success_rate']:.2f} (dist {row['success_distance_rate']:.2f})  "
            f"mean policy {'ok' if row['mean_policy_success'] else '--'}  {row['wall_s']:.2f} s/it  "
            f"ETA {_duration(eta)}"
        )
        if self.tty:
            self.stream.write("\r" + line + ("\n" if done == total else ""))
            self.open_line = done != total
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def _train(args) -> int:
    from .learn import CEMConfig, train
    from .learn.tasks import default_init_std, task_spec

    task_kwargs, starts = _task_kwargs(args)
    if args.min_std is None:
        args.min_std = 0.0 if args.paper else task_spec(args.task).robust_min_std
    validation, every, scenes = _validation_args(args, task_kwargs)
    if args.paper and (args.start_score != "mean" or args.success_bonus != 0.0):
        raise ValueError("--paper: the paper scores a sample by its return; drop --start-score/--success-bonus")
    if args.paper and args.restarts != 1:
        raise ValueError("--paper: the paper runs one CEM per seed; drop --restarts")
    if args.restarts < 1:
        raise ValueError(f"--restarts: expected an integer >= 1, got {args.restarts}")
    if args.restarts > 1 and not 1 <= args.screen_iterations < args.iterations:
        raise ValueError(f"--screen-iterations: expected 1 <= N < --iterations ({args.iterations}), "
                         f"got {args.screen_iterations}")
    cem = CEMConfig(
        num_samples=args.num_samples, num_elites=args.num_elites,
        init_std=default_init_std(args.task) if args.init_std is None else args.init_std,
        iterations=args.iterations, reject_initial_action=not args.no_reject, std_ddof=args.std_ddof,
        min_std=args.min_std,
    )
    bar = None if args.quiet else _ProgressBar(f"{args.task} seed {args.seed}")
    # Ctrl-C must stop the run even when this process inherited SIGINT ignored (a background
    # job of a non-interactive shell does): Python then installs no KeyboardInterrupt handler.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        kwargs = dict(
            cem=cem, task_kwargs=task_kwargs, backend=args.backend, num_workers=args.workers, progress=bar,
            starts=starts, threads=args.threads, validation=validation, validation_every=every,
            validation_scenes=scenes, init_from=args.init_from, start_score=args.start_score,
            success_bonus=args.success_bonus,
        )
        if args.restarts > 1:
            from .learn.restarts import train_with_restarts

            run = train_with_restarts(args.out, args.task, args.seed, restarts=args.restarts,
                                      screen_iterations=args.screen_iterations, iterations=args.iterations,
                                      **kwargs)
            res, record = run.result, run.record
        else:
            res, record = train(args.out, task=args.task, seed=args.seed, **kwargs), None
    except KeyboardInterrupt:
        from .learn import saved_iteration

        # every file is replaced atomically: the directory holds the last completed iteration
        lead = "\n" if bar is not None and bar.open_line else ""
        where = "" if args.restarts > 1 else f" at iteration {saved_iteration(args.out)}"
        print(f"{lead}interrupted{where}; run the same command to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGINT, previous)
    if res.resumed_from:
        print(f"resumed {res.out} at iteration {res.resumed_from}")
    if record is not None:
        c = record.candidates[record.chosen]
        scores = ", ".join(f"r{x.index} {x.screen_score:.1f}" for x in record.candidates)
        print(f"restarts: screening scores after {record.screen_iterations} iterations {scores}; ran on r{c.index} "
              f"(seed {c.seed}) and copied it into {args.out} (restarts.json)")
    f, b = res.final_evaluation, res.best_evaluation
    print(
        f"{args.task} seed {args.seed}: final mean return {f['return']:.1f} success {f['success']} "
        f"(distance criterion {f['success_distance']}, final distance {f['final_distance']:.4f} m); "
        f"best sample return {b['return']:.1f} success {b['success']}"
    )
    fresh, v = f.get("fresh_starts"), res.validated_evaluation
    if fresh and fresh["n"] > 1 and not v and not _has_start_noise(args.task, task_kwargs):
        print(f"final mean on the {fresh['n']} training starts (no start noise): success {fresh['success_rate']:.2f}, "
              f"mean return {fresh['mean_return']:.1f}; best sample on the same starts (they scored it): success "
              f"{b['fresh_starts']['success_rate']:.2f} (best.safetensors; --checkpoint best in es-impedance eval)")
    elif fresh and fresh["n"] > 1:
        print(f"final mean on {fresh['n']} fresh starts: success {fresh['success_rate']:.2f}, "
              f"mean return {fresh['mean_return']:.1f} (best sample: {b['fresh_starts']['success_rate']:.2f})"
              + ("" if v else "; the deliverable is final.safetensors"))
    if v:
        it = v["validation"]["iteration"]
        print(f"validated mean (the mean of iteration {it}, best on {v['validation']['n']} validation starts): "
              f"success {v['fresh_starts']['success_rate']:.2f} on the fresh starts, mean return "
              f"{v['fresh_starts']['mean_return']:.1f}; the deliverable is validated.safetensors")
    print(f"wrote {args.out}/final.safetensors, best.safetensors{', validated.safetensors' if v else ''}, "
          "log.csv, log.jsonl, summary.json")
    return 0


def _has_start_noise(task: str, task_kwargs: dict) -> bool:
    from .learn.tasks import make_task_config
    from .learn.validation import config_has_start_noise

    return config_has_start_noise(make_task_config(task, task_kwargs))


def _eval(args) -> int:
    from pathlib import Path

    from .learn.plots import PLOT_SUFFIXES
    from .video import check_video_path

    # every output is checked before the episodes run
    if args.video is not None:
        check_video_path(args.video)
    for name, path, suffixes in (("--plot", args.plot, PLOT_SUFFIXES), ("--json", args.json, (".json",))):
        if path is not None:
            if Path(path).suffix.lower() not in suffixes:
                raise ValueError(f"{name}: expected a file name ending in {' or '.join(suffixes)}, got {path!r}")
            if not Path(path).parent.is_dir():
                raise ValueError(f"{name}: the folder {str(Path(path).parent)!r} does not exist")
    from .learn.evaluate import evaluate_run, load_run_policy
    from .learn.tasks import make_task

    ev, paths, (frames, fps) = evaluate_run(
        args.run_dir, checkpoint=args.checkpoint, starts=args.starts, start_noise=args.start_noise, seed=args.seed,
        hole=args.hole,
        video_episodes=args.video_episodes if args.video else 0, render_size=(args.width, args.height),
    )
    print(ev.line())
    if args.json:
        Path(args.json).write_text(ev.to_json() + "\n")
        print(f"wrote {args.json}")
    if args.video:
        from .video import write_video

        written = write_video(args.video, frames, fps)
        shown = min(args.video_episodes, ev.n)
        print(f"wrote {written}: {len(frames)} frames at {fps:g} fps ({shown} episode{'s' * (shown != 1)}, real time)")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from .learn import read_log
        from .learn.plots import plot_evaluation

        config, policy, label = load_run_policy(args.run_dir, args.checkpoint)
        env = make_task(config["task"], config.get("task_kwargs") or {})
        fig = plot_evaluation(policy, env, config["task"], paths, [e.success for e in ev.episodes],
                              rows=read_log(args.run_dir), title=f"{config['task']} {label}: "
                              f"{sum(e.success for e in ev.episodes)}/{ev.n} inserted (white)")
        fig.savefig(args.plot, dpi=100)
        plt.close(fig)
        print(f"wrote {args.plot}")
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
    tr = sub.add_parser(
        "train", help="train an ES policy with CEM (resumes when --out holds a run)",
        formatter_class=_DefaultsFormatter,
        description="Train (or resume) an energy-shaping policy with CEM. Every argument is checked before anything "
                    "is written into --out; a directory that is neither empty nor a run is refused, and so is a run "
                    "of other settings. Ctrl-C stops the run (exit 130) with every completed iteration saved: run "
                    "the same command to resume.",
    )
    tr.add_argument("task", choices=["block2d", "peg"], help="the learning task")
    tr.add_argument("--seed", type=int, default=0, help="seeds the policy initialisation, CEM and evaluations")
    tr.add_argument("--iterations", type=int, default=100, help="total CEM iterations (a larger value extends a run)")
    tr.add_argument("--out", required=True, help="run directory (logs, state, policies); required")
    tr.add_argument("--backend", choices=["local", "ray"], default="local", help="where rollouts run")
    tr.add_argument("--workers", type=int, default=None, help="Ray actors (backend ray; default: the CPU count, at most 8)")
    tr.add_argument("--num-samples", type=int, default=15, help="CEM samples per iteration (paper)")
    tr.add_argument("--num-elites", type=int, default=3, help="CEM elites (paper)")
    tr.add_argument("--init-std", type=float, default=None,
                    help="initial CEM std (default: block2d 0.25 as the authors' final code, peg 0.2 as the paper)")
    tr.add_argument("--std-ddof", type=int, choices=[0, 1], default=1,
                    help="elite std: 1 = unbiased (authors' code, default), 0 = maximum likelihood")
    tr.add_argument("--min-std", type=float, default=None,
                    help="floor on the CEM std (default: block2d 0.02, peg 0.05; with --paper 0 = none, as the paper)")
    tr.add_argument("--no-reject", action="store_true", help="keep samples whose initial action exceeds the limits")
    tr.add_argument("--start", default=None,
                    help="block2d start(s): a name (default, upper_left, right), a comma list of names, or X,Y in m")
    tr.add_argument("--starts", type=int, default=None,
                    help="K starts per sample and iteration, common to all samples (default: block2d 5, peg 4; "
                         "a list of n named starts: a multiple of n with noise, n without)")
    tr.add_argument("--start-noise", type=float, default=None,
                    help="sigma of the start distribution: block2d m per axis (default 0.05), peg rad per joint "
                         "(default 0.1)")
    tr.add_argument("--reward-distance", choices=["euclidean", "geodesic"], default=None,
                    help="block2d: the distance in the reward's position term; geodesic = the shortest path "
                         "around the walls (default: euclidean, the paper's)")
    tr.add_argument("--start-score", choices=["mean", "worst", "successes"], default="mean",
                    help="a sample's score over its K starts: the mean or the worst start's (return + bonus), "
                         "or successes: the bonus per successful start plus the worst return")
    tr.add_argument("--success-bonus", type=float, default=0.0, metavar="B",
                    help="added to an episode's return when it succeeds, before --start-score")
    tr.add_argument("--restarts", type=int, default=1, metavar="R",
                    help="screen R candidate runs (seeds S, S+1000, ...) for --screen-iterations and run the best "
                         "on (es_impedance.learn.restarts; default 1: one run)")
    tr.add_argument("--screen-iterations", type=int, default=40, metavar="N",
                    help="with --restarts: iterations each candidate runs before the choice")
    tr.add_argument("--init-from", default=None, metavar="POLICY",
                    help="warm start: the initial CEM mean is this policy file's parameters (the task's "
                         "architecture; the run keeps a copy, init.safetensors, and resumes only with the same file)")
    tr.add_argument("--validation", type=int, default=None, metavar="V",
                    help="score the CEM means on V validation starts per scene (apart from the training and the "
                         "fresh evaluation starts) and deliver the best as validated.safetensors "
                         "(default: block2d 20, peg 20; 0 = off, the default with --paper)")
    tr.add_argument("--validation-every", type=int, default=None, metavar="N",
                    help="validate the mean of every N-th iteration and the final one (default: block2d 1, peg 5)")
    tr.add_argument("--validation-hole", nargs="+", choices=["sim", "physical"], default=None,
                    help="peg: the holes to validate in (default: sim physical, our square hole and the paper's "
                         "physical one)")
    tr.add_argument("--paper", action="store_true",
                    help="the paper's setting: one nominal start per sample (K = 1, no noise)")
    tr.add_argument("--threads", type=int, default=2, help="rollout threads (identical numbers for any value)")
    tr.add_argument("--joint-noise", type=float, default=None,
                    help="peg: the same as --start-noise (rad per joint)")
    tr.add_argument("--robot", default=None,
                    help="peg: the arm (default yumi_right; yumi_left, panda, panda_hand); the hole goes under its tool at home")
    tr.add_argument("--hole", choices=["sim", "physical"], default=None,
                    help="peg: sim = the authors' scene (square, 2 mm clearance, frictionless; default), physical = "
                         "the paper's physical hole (round, 1 mm clearance, friction 0.3)")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
    tr.set_defaults(func=_train)
    ev = sub.add_parser(
        "eval", help="evaluate a training run on fresh starts; optional video and plot",
        formatter_class=_DefaultsFormatter,
        description="Play a run's checkpoint from fresh starts through the gymnasium API and report the success "
                    "rate, insertion depth and return; optionally write a video of the first episodes (MP4 with "
                    "imageio-ffmpeg, else GIF; offscreen MuJoCo, MUJOCO_GL=egl is chosen when there is no "
                    "display) and the potential/trajectory plot with the learning curve.",
    )
    ev.add_argument("run_dir", help="a run directory written by `es-impedance train`")
    ev.add_argument("--checkpoint", default="deliverable",
                    help="deliverable (validated for a run trained with validation, else final), final (the final "
                         "CEM mean), validated (the mean best on the validation starts), best (best sample) or a file")
    ev.add_argument("--starts", type=int, default=20, help="episodes (starts) when the start distribution has noise")
    ev.add_argument("--start-noise", type=float, default=None,
                    help="start noise sigma: block2d m per axis, peg rad per joint (default: the run's own)")
    ev.add_argument("--seed", type=int, default=1_000_000, help="episode k resets with seed SEED + k")
    ev.add_argument("--hole", choices=["sim", "physical"], default=None,
                    help="peg: evaluate in this scene instead of the run's own (sim: the authors' square hole, "
                         "physical: the paper's round 1 mm-clearance hole with friction)")
    ev.add_argument("--video", default=None, help="write a video of the first episodes (.mp4 or .gif)")
    ev.add_argument("--video-episodes", type=int, default=3, help="episodes in the video")
    ev.add_argument("--width", type=int, default=320, help="video width (pixels)")
    ev.add_argument("--height", type=int, default=320, help="video height (pixels)")
    ev.add_argument("--plot", default=None, help="write the potential/trajectory plot (.png, .pdf or .svg)")
    ev.add_argument("--json", default=None, help="write the evaluation as JSON")
    ev.set_defaults(func=_eval)
    fd = sub.add_parser(
        "fit-demos", help="fit an ES policy to demonstrations (LASA shapes or your CSV recordings)",
        formatter_class=_DefaultsFormatter,
        description="Fit an energy-shaping policy to demonstrated trajectories (es_impedance.learn.demonstrations) "
                    "and write the policy, its certificate, a figure and summary.json into --out. Every argument "
                    "and input file is checked before anything is written.",
    )
    from .demonstrations_cli import add_fit_demos_arguments, fit_demos  # argparse only; imports nothing heavy

    add_fit_demos_arguments(fd).set_defaults(func=fit_demos)
    from .egm.app import add_arguments as _yumi_arguments  # argparse only; imports nothing heavy

    yumi = sub.add_parser("yumi", help="run a policy on a YuMi arm over ABB EGM (or --loopback)")
    _yumi_arguments(yumi).set_defaults(func=_yumi)
    return ap


def main(argv=None) -> int:
    from .envs.render import ensure_headless_gl

    ensure_headless_gl()  # MUJOCO_GL=egl without a display, before anything imports mujoco
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ESImpedanceError, ValueError, OSError) as exc:
        print(f"es-impedance: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
