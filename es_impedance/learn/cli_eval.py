"""The ``eval`` subcommand of ``es-impedance`` (:mod:`es_impedance.cli` builds the parser):
its arguments (the tasks' noise units and scene variants from the registry) and what it runs
(:func:`~es_impedance.learn.evaluate.evaluate_run`, optional video, plot and JSON)."""

from __future__ import annotations

from ..envs.registration import scene_options

__all__ = ["add_eval_arguments", "eval_command"]


def eval_command(args) -> int:
    """``es-impedance eval``: evaluate a run's checkpoint (:func:`~es_impedance.learn.evaluate.evaluate_run`)."""
    from pathlib import Path

    from .plots import PLOT_SUFFIXES
    from .video import check_video_path

    # every argument and output is checked before the episodes run
    for name, v, low in (("--starts", args.starts, 1), ("--video-episodes", args.video_episodes, 1),
                         ("--width", args.width, 1), ("--height", args.height, 1), ("--seed", args.seed, 0)):
        if v < low:
            raise ValueError(f"{name}: expected an integer >= {low}, got {v}")
    if args.video is not None:
        check_video_path(args.video)
    for name, path, suffixes in (("--plot", args.plot, PLOT_SUFFIXES), ("--json", args.json, (".json",))):
        if path is not None:
            if Path(path).suffix.lower() not in suffixes:
                raise ValueError(f"{name}: expected a file name ending in {' or '.join(suffixes)}, got {path!r}")
            if not Path(path).parent.is_dir():
                raise ValueError(f"{name}: the folder {str(Path(path).parent)!r} does not exist")
    import sys

    from .evaluate import eval_progress_line, evaluate_run, load_run_policy, read_run_config
    from .tasks import make_task, task_spec

    if args.plot is not None and task_spec(task := read_run_config(Path(args.run_dir))["task"]).plot_plane is None:
        raise ValueError(f"--plot: the {task} task has no figure (its TaskSpec has no plot_plane)")
    ev, paths, (frames, fps) = evaluate_run(
        args.run_dir, checkpoint=args.checkpoint, starts=args.starts, start_noise=args.start_noise, seed=args.seed,
        **{name: getattr(args, name) for name in scene_options()},
        video_episodes=args.video_episodes if args.video else 0, render_size=(args.width, args.height),
        progress=lambda *a: print(eval_progress_line(*a), file=sys.stderr, flush=True),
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

        from . import read_log
        from .plots import plot_evaluation

        config, policy, label = load_run_policy(args.run_dir, args.checkpoint)
        env = make_task(config["task"], config.get("task_kwargs") or {})
        fig = plot_evaluation(policy, env, config["task"], paths, [e.success for e in ev.episodes],
                              rows=read_log(args.run_dir), title=f"{config['task']} {label}: "
                              f"{sum(e.success for e in ev.episodes)}/{ev.n} inserted (white)")
        fig.savefig(args.plot, dpi=100)
        plt.close(fig)
        print(f"wrote {args.plot}")
    return 0


def add_eval_arguments(ev) -> None:
    """The arguments of ``es-impedance eval``."""
    from ..envs.registration import task_specs

    specs = task_specs()
    ev.add_argument("run_dir", help="a run directory written by `es-impedance train`")
    ev.add_argument("--checkpoint", default="deliverable",
                    help="deliverable (validated for a run trained with validation, else final), final (the final "
                         "CEM mean), validated (the mean best on the validation starts), best (best sample) or a file")
    ev.add_argument("--starts", type=int, default=20, help="episodes (starts) when the start distribution has noise")
    ev.add_argument("--start-noise", type=float, default=None,
                    help="start noise sigma: " + ", ".join(f"{t.name} {t.noise_description}" for t in specs)
                         + " (default: the run's own)")
    ev.add_argument("--seed", type=int, default=1_000_000, help="episode k resets with seed SEED + k")
    for name in scene_options():
        owners = [t for t in specs if t.scenes is not None and t.scenes.option == name]
        ev.add_argument(f"--{name}", choices=list(owners[0].scenes.names), default=None,
                        help=f"{', '.join(t.name for t in owners)}: evaluate in this scene instead of the run's own "
                             f"({owners[0].scenes.help})")
    ev.add_argument("--video", default=None, help="write a video of the first episodes (.mp4 or .gif)")
    ev.add_argument("--video-episodes", type=int, default=3, help="episodes in the video")
    ev.add_argument("--width", type=int, default=320, help="video width (pixels)")
    ev.add_argument("--height", type=int, default=320, help="video height (pixels)")
    ev.add_argument("--plot", default=None, help="write the potential/trajectory plot (.png, .pdf or .svg)")
    ev.add_argument("--json", default=None, help="write the evaluation as JSON")
