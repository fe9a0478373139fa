"""The ``train`` subcommand of ``es-impedance`` (:mod:`es_impedance.cli` builds the parser):
its arguments, derived from the task and optimiser registries (each task's
:class:`~es_impedance.envs.registration.TaskOption` and scene variants, each optimiser's
:class:`~es_impedance.learn.optimizers.SettingOption`; the help texts list the registered
defaults), and what it runs (:func:`~es_impedance.learn.train`, with a progress bar).

An option a task or an optimiser declares is added once per flag; given for a task or an
optimiser that does not declare it, it is refused naming the one that does. Defaults that
depend on the task or on ``--paper`` are resolved here from the specs, never written twice.
"""

from __future__ import annotations

import signal
import sys

from ..envs.registration import scene_options, task_options
from .optimizers import optimizers_with, setting_options
from .restarts import SCREEN_BY

__all__ = ["ProgressBar", "add_train_arguments", "command_train_arguments", "train_arguments", "train_command"]


def _task_kwargs(args) -> tuple[dict, int]:
    """(task_kwargs, K): the start distribution of a training run (robust by default,
    the paper's single nominal start with --paper; the task's TaskSpec)."""
    from ..envs.registration import option_refusal, scene_refusal
    from .tasks import make_task_config, task_spec

    spec = task_spec(args.task)
    own = {o.flag: o for o in spec.options}
    kw = {}
    for option in task_options():
        value = getattr(args, option.dest)
        if value is None:
            continue
        if option.flag not in own:
            raise ValueError(option_refusal(option.flag))
        option = own[option.flag]
        if option.alias is not None:  # the task's own name of a common option
            alias = option.alias[2:].replace("-", "_")
            if getattr(args, alias) is not None:
                raise ValueError(f"{option.flag}: give either {option.flag} or {option.alias}, not both")
            setattr(args, alias, value)
            continue
        if args.paper and option.paper is not None and value not in option.paper:
            raise ValueError(f"--paper: {option.paper_reason}; drop {option.flag}")
        kw = option.apply(kw, value)
    for name in scene_options():
        value = getattr(args, name)
        if value is not None:
            if spec.scenes is None or spec.scenes.option != name:
                raise ValueError(f"--{scene_refusal(name)}")
            kw = spec.scenes.kwargs(kw, value)
    n_named = 1 if spec.count_starts is None else spec.nominal_start_count(make_task_config(args.task, kw))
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
    """(V, every, scenes) of --validation, --validation-every, --validation-<scene> (task
    defaults; none with --paper)."""
    from ..envs.registration import scene_refusal
    from .tasks import task_spec

    spec = task_spec(args.task)
    if args.validation is not None and args.validation < 0:
        raise ValueError(f"--validation: expected an integer >= 0, got {args.validation}")
    if args.validation_every is not None and args.validation_every < 1:
        raise ValueError(f"--validation-every: expected an integer >= 1, got {args.validation_every}")
    names = None
    for name in scene_options():
        value = getattr(args, f"validation_{name}")
        if value is not None:
            if spec.scenes is None or spec.scenes.option != name:
                raise ValueError(f"--validation-{scene_refusal(name)}")
            names = tuple(value)
    V = (0 if args.paper else spec.robust_validation) if args.validation is None else args.validation
    every = spec.robust_validation_every if args.validation_every is None else args.validation_every
    names = spec.robust_validation_scenes if names is None else names
    if not V:
        return 0, 1, []
    return V, every, [spec.scenes.kwargs(task_kwargs, n) for n in names]


def _physics(args) -> str:
    """The physics of the training rollouts (--physics; the task's reference by default)."""
    from ..envs.registration import REFERENCE_PHYSICS
    from .tasks import task_spec

    if args.physics is None:
        return REFERENCE_PHYSICS
    spec = task_spec(args.task)
    if spec.physics is None:
        raise ValueError(f"--physics: the {args.task} task has no physics variants (only "
                         f"{', '.join(_tasks_with_physics())})")
    if args.physics not in spec.physics.names:
        raise ValueError(f"--physics: expected one of {list(spec.physics.names)} for the {args.task} task, "
                         f"got {args.physics!r}")
    return args.physics


def _tasks_with_physics() -> list[str]:
    from ..envs.registration import task_specs

    return [t.name for t in task_specs() if t.physics is not None]


def _optimizer_settings(args):
    """The optimiser's settings: its defaults for the task (robust, or the paper's with
    --paper) with the options given on the command line."""
    from .optimizers import optimizer_spec
    from .tasks import task_spec

    spec = optimizer_spec(args.optimizer)
    own = {o.flag: o for o in spec.options}
    given = {}
    for option in setting_options():
        value = getattr(args, option.dest)
        if value is None:
            continue
        if option.flag not in own:
            owners = ", ".join(s.name for s in optimizers_with(option.flag))
            raise ValueError(f"{option.flag}: a setting of the {owners} optimizer, not of {spec.name} "
                             f"(--optimizer {spec.name})")
        given[own[option.flag].field] = own[option.flag].setting(value)
    settings = spec.default_settings(task_spec(args.task), not args.paper)
    return spec.settings.from_dict({**settings.to_dict(), **given, "iterations": args.iterations})


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class ProgressBar:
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


def train_arguments(args) -> dict:
    """The keyword arguments that ``es-impedance train`` passes to
    :func:`~es_impedance.learn.train` for the parsed ``args``, all but ``out``, ``task``,
    ``seed`` and ``progress`` (the optimiser settings with ``--iterations``, the start
    distribution, K, validation, scoring, warm start, backend and threads; the robust task
    defaults where an option is not given, the paper's with ``--paper``). Every option is
    checked first (ValueError naming it); ``--restarts``/``--screen-iterations`` are checked
    here and applied by :func:`train_command`."""
    if args.threads < 1:  # before anything is written into --out
        raise ValueError(f"--threads: expected an integer >= 1 (rollout threads), got {args.threads}")
    task_kwargs, starts = _task_kwargs(args)
    physics = _physics(args)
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
    if args.screen_by == "validation" and not validation:
        raise ValueError("--screen-by validation: the run validates nothing (--validation 0); give --validation V")
    return dict(
        optimizer=_optimizer_settings(args), task_kwargs=task_kwargs, backend=args.backend, num_workers=args.workers,
        starts=starts, threads=args.threads, validation=validation, validation_every=every,
        validation_scenes=scenes, init_from=args.init_from, start_score=args.start_score,
        success_bonus=args.success_bonus, physics=physics,
    )


def command_train_arguments(task: str, options=()) -> dict:
    """:func:`train_arguments` of the command line ``es-impedance train TASK [OPTIONS...]``
    (``options``: further command-line words, e.g. ``["--iterations", "40"]``; none: the
    command's defaults, the robust, validated training). The same parser and the same
    resolution as the command, so a caller trains exactly what the command would.
    ``--out``, ``--seed``, ``--quiet`` and ``--restarts`` are the caller's (refused here)."""
    import argparse

    class Refusing(argparse.ArgumentParser):
        def error(self, message):  # argparse would print the usage and exit the caller's process
            raise ValueError(f"es-impedance train {task}: {message}")

    options = [str(o) for o in options]
    for flag in ("--out", "--seed", "--quiet", "--restarts", "--screen-iterations", "--screen-by"):
        if any(o == flag or o.startswith(flag + "=") for o in options):
            raise ValueError(f"{flag}: not a training setting; the caller chooses it")
    parser = Refusing(prog="es-impedance train", allow_abbrev=False)  # as the command: no abbreviated flags
    add_train_arguments(parser)
    args = parser.parse_args([task, "--out", "unused", *options])
    return train_arguments(args)


def train_command(args) -> int:
    """``es-impedance train``: train (or resume) a run (:func:`~es_impedance.learn.train`)."""
    from . import train

    kwargs = train_arguments(args)
    bar = None if args.quiet else ProgressBar(f"{args.task} seed {args.seed}")
    # Ctrl-C must stop the run even when this process inherited SIGINT ignored (a background
    # job of a non-interactive shell does): Python then installs no KeyboardInterrupt handler.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        kwargs = dict(kwargs, progress=bar)
        if args.restarts > 1:
            from .restarts import train_with_restarts

            run = train_with_restarts(args.out, args.task, args.seed, restarts=args.restarts,
                                      screen_iterations=args.screen_iterations, iterations=args.iterations,
                                      screen_by=args.screen_by, **kwargs)
            res, record = run.result, run.record
        else:
            res, record = train(args.out, task=args.task, seed=args.seed, **kwargs), None
    except KeyboardInterrupt:
        from . import saved_iteration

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
        scores = ", ".join(f"r{x.index} {x.screen_score:.1f}" if x.screen_success_rate is None else
                           f"r{x.index} {100 * x.screen_success_rate:.0f} % (return {x.screen_score:.1f})"
                           for x in record.candidates)
        by = "" if record.screen_by == "best_return" else " (best validated mean)"
        print(f"restarts: screening scores{by} after {record.screen_iterations} iterations {scores}; ran on r{c.index} "
              f"(seed {c.seed}) and copied it into {args.out} (restarts.json)")
    f, b = res.final_evaluation, res.best_evaluation
    print(
        f"{args.task} seed {args.seed}: final mean return {f['return']:.1f} success {f['success']} "
        f"(distance criterion {f['success_distance']}, final distance {f['final_distance']:.4f} m); "
        f"best sample return {b['return']:.1f} success {b['success']}"
    )
    fresh, v = f.get("fresh_starts"), res.validated_evaluation
    if fresh and fresh["n"] > 1 and not v and not _has_start_noise(args.task, kwargs["task_kwargs"]):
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
    if kwargs["physics"] != "reference":
        print(f"trained in the {kwargs['physics']} physics; validated and evaluated (every figure above, "
              "summary.json) in the reference physics")
    print(f"wrote {args.out}/final.safetensors, best.safetensors{', validated.safetensors' if v else ''}, "
          "log.csv, log.jsonl, summary.json")
    return 0


def _has_start_noise(task: str, task_kwargs: dict) -> bool:
    from .tasks import make_task_config
    from .validation import config_has_start_noise

    return config_has_start_noise(make_task_config(task, task_kwargs))


def _per_task(specs, value) -> str:
    """A default per task: "5" when every task has it, else "block2d 5, peg 4"."""
    values = [value(t) for t in specs]
    if len(set(map(repr, values))) == 1:
        return f"{values[0]:g}" if isinstance(values[0], float) else str(values[0])
    return ", ".join(f"{t.name} {v:g}" if isinstance(v, float) else f"{t.name} {v}" for t, v in zip(specs, values))


def _setting_defaults(option, specs) -> str:
    """" (default: ...)" of an optimiser setting: per optimiser that has it, per task when the
    tasks' defaults differ, and the --paper default when it differs from the robust one."""
    if option.switch:
        return ""
    parts = []
    owners = optimizers_with(option.flag)
    for spec in owners:
        field = next(o.field for o in spec.options if o.flag == option.flag)
        text = _per_task(specs, lambda t: getattr(spec.default_settings(t, True), field))
        paper = _per_task(specs, lambda t: getattr(spec.default_settings(t, False), field))
        if paper != text:
            text += f"; with --paper {paper}"
        parts.append(f"{spec.name} {text}" if len(owners) > 1 else text)
    return f" (default: {'; '.join(parts)})"


def add_train_arguments(tr) -> None:
    """The arguments of ``es-impedance train`` (the tasks' and optimisers' from their registries)."""
    from ..envs.registration import task_specs
    from .optimizers import optimizer_specs

    specs = task_specs()
    tr.add_argument("task", choices=[s.name for s in specs], help="the learning task")
    tr.add_argument("--seed", type=int, default=0, help="seeds the policy initialisation, the search and evaluations")
    tr.add_argument("--iterations", type=int, default=100, help="total iterations (a larger value extends a run)")
    tr.add_argument("--out", required=True, help="run directory (logs, state, policies); required")
    tr.add_argument("--backend", choices=["local", "ray"], default="local", help="where rollouts run")
    tr.add_argument("--workers", type=int, default=None, help="Ray actors (backend ray; default: the CPU count, at most 8)")
    optimizers = optimizer_specs()
    tr.add_argument("--optimizer", choices=[o.name for o in optimizers], default="cem",
                    help="the search: " + "; ".join(f"{o.name}: {o.summary}" for o in optimizers))
    for option in setting_options():
        kwargs = option.argparse_kwargs(optimizers)
        kwargs["help"] = (kwargs["help"] + _setting_defaults(option, specs)).strip()
        tr.add_argument(option.flag, **kwargs)
    tr.add_argument("--starts", type=int, default=None,
                    help="K starts per sample and iteration, common to all samples (default: "
                         + _per_task(specs, lambda t: t.robust_starts)
                         + "; a list of n named starts: a multiple of n with noise, n without)")
    tr.add_argument("--start-noise", type=float, default=None,
                    help="sigma of the start distribution: " + ", ".join(
                        f"{t.name} {t.noise_description} (default {t.robust_noise:g})" for t in specs))
    for option in task_options():
        kwargs = option.argparse_kwargs(specs)
        owners = [t.name for t in specs if any(o.flag == option.flag for o in t.options)]
        kwargs["help"] = f"{', '.join(owners)}: {kwargs['help']}"
        tr.add_argument(option.flag, **kwargs)
    for name in scene_options():
        owners = [t for t in specs if t.scenes is not None and t.scenes.option == name]
        names = owners[0].scenes.names
        tr.add_argument(f"--{name}", choices=list(names), default=None,
                        help=f"{', '.join(t.name for t in owners)}: {owners[0].scenes.help}")
        tr.add_argument(f"--validation-{name}", nargs="+", choices=list(names), default=None,
                        help=f"{', '.join(t.name for t in owners)}: {owners[0].scenes.validation_help}")
    owners = [t for t in specs if t.physics is not None]
    if owners:
        names = list(dict.fromkeys(n for t in owners for n in t.physics.names))
        tr.add_argument("--physics", choices=names, default=None,
                        help=f"{', '.join(t.name for t in owners)}: {owners[0].physics.help}")
    else:
        tr.set_defaults(physics=None)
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
    tr.add_argument("--screen-by", choices=SCREEN_BY, default="best_return",
                    help="with --restarts: the candidate's best sample score (best_return, the default) or its best "
                         "validated mean (validation: most insertions on the validation starts, then the return)")
    tr.add_argument("--init-from", default=None, metavar="POLICY",
                    help="warm start: the initial mean is this policy file's parameters (the task's "
                         "architecture; the run keeps a copy, init.safetensors, and resumes only with the same file)")
    tr.add_argument("--validation", type=int, default=None, metavar="V",
                    help="score the means on V validation starts per scene (apart from the training and the "
                         "fresh evaluation starts) and deliver the best as validated.safetensors "
                         f"(default: {_per_task(specs, lambda t: t.robust_validation)}; 0 = off, the default with "
                         "--paper)")
    tr.add_argument("--validation-every", type=int, default=None, metavar="N",
                    help="validate the mean of every N-th iteration and the final one (default: "
                         f"{_per_task(specs, lambda t: t.robust_validation_every)})")
    tr.add_argument("--paper", action="store_true",
                    help="the paper's setting: one nominal start per sample (K = 1, no noise)")
    tr.add_argument("--threads", type=int, default=2, help="rollout threads (identical numbers for any value)")
    tr.add_argument("--quiet", action="store_true", help="no progress bar")
