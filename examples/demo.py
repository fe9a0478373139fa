"""The main job on a built-in default: train the default (robust, validated) block policy of
``es-impedance train block2d``, certify it, measure it on fresh starts, plot and film it.

    python examples/demo.py [--out out/demo] [--seed 0] [--iterations 100] [--fresh 400] [--no-video]

1. Trains ESPolicy(2, (16, 16), (8, 8)) (559 parameters) on Block2DInsertion with exactly
   the settings of ``es-impedance train block2d --iterations N`` (the command's own parser
   and defaults, :func:`~es_impedance.learn.cli_train.command_train_arguments`; nothing is
   configured here; today:) CEM with 15 samples, 3 elites, initial std 0.25 and a std floor of
   0.02; K = 5 starts per sample and iteration, drawn around (0.4, -0.7) m with sigma 0.05 m
   per axis; the CEM mean of every iteration scored on 20 validation starts. Into OUT/run
   (resumable; logs, final / best / validated policies). N = 100 by default, the command's
   default: the whole run, not a shortened one.
2. The deliverable is the command's: ``validated.safetensors``, the CEM mean that scored
   best on the validation starts (:func:`~es_impedance.learn.evaluate.load_run_policy`,
   checkpoint "deliverable"). Certifies it with ``verify.certify`` and prints the
   certificate (JSON in OUT/certificate.json).
3. Measures the deliverable on fresh starts: ``--fresh`` M (400) draws from the task's start
   distribution (N((0.4, -0.7) m, (0.05 m)^2 I) per axis, clipped to the joints, redrawn off
   the walls) with ``default_rng(--fresh-seed)`` (777: the 400 fresh starts of
   experiments/RESULTS.md, so the numbers compare). Checked, not assumed: none of them is a
   start that a training iteration or the validation drew (the demo recomputes those and
   refuses a seed whose draws coincide). All M in one batched rollout (the training's
   rollout code; the gymnasium episodes below give the same outcomes). Then the three
   named starts (default, upper_left, right), played through the gymnasium API. The final
   CEM mean is reported on the same starts next to it. OUT/report.json holds every start
   and outcome.
4. Writes OUT/demo.png: the learned shaped potential V_d over the workspace with the slot
   walls and closed-loop block paths, for the initial policy (iteration 0, the named starts)
   and the deliverable (the named starts, the filmed fresh starts, and every fresh start
   as a dot: white inserted, red cross not); and the learning curve (return of the CEM
   mean, sample and validation success per iteration; the validated iteration marked).
5. Writes OUT/demo.mp4 (OUT/demo.gif without imageio-ffmpeg): the deliverable from the
   three named starts, then from up to ``--film-fresh`` (4) fresh starts in draw order,
   chosen failures first (up to half of them) so that a failure is shown when there is
   one, each labelled with its start and outcome; rendered offscreen by MuJoCo (real time, 2 s an episode;
   MUJOCO_GL=egl is chosen when there is no display). ``--no-video`` skips the video.

Prints the report: the deliverable's success on the M fresh starts and on the named
starts, the final mean's next to it. Exits 1 when the certificate fails; 2 when OUT/run holds a
run of other settings (an earlier demo's: remove it) or the fresh-start seed collides with a
training or validation draw.

Time: 44.7 s in a fresh clone on the quiet two-core machine (64.7 s of CPU time); 86-107 s
over three runs on two cores that other jobs kept busy (load average 3-5; 60-63 s of CPU time): training (100 iterations of (15 + 1) x 5 + 20
episodes) 61-68 s, the certificate 12-16 s, the video 8-16 s. Under the two minutes
``make demo`` is meant to take with the full default run, not a shortened one.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from es_impedance.envs.render import ensure_headless_gl  # noqa: E402

ensure_headless_gl()  # offscreen MuJoCo (MUJOCO_GL=egl) without a display: before mujoco is imported

import verify  # noqa: E402
from es_impedance.exceptions import ESImpedanceError  # noqa: E402
from es_impedance.envs.rollout import prepare_population, rollout_starts  # noqa: E402
from es_impedance.learn import make_policy, make_task, train  # noqa: E402
from es_impedance.learn.cli_train import command_train_arguments  # noqa: E402
from es_impedance.learn.evaluate import load_run_policy, play_episode  # noqa: E402
from es_impedance.learn.plots import draw_learning_curve, draw_potential  # noqa: E402
from es_impedance.learn.train import iteration_starts  # noqa: E402
from es_impedance.learn.validation import validation_starts  # noqa: E402
from es_impedance.learn.video import label_frames  # noqa: E402

TASK = "block2d"
STARTS = ("default", "upper_left", "right")
FRESH, FRESH_SEED = 400, 777  # the fresh starts of experiments/RESULTS.md (default_rng(777))
VIDEO_STRIDE = 4  # policy steps per frame: 25 fps of the 100 Hz block task, real time (keeps make demo fast)


def named_rollouts(env, policy, film=False):
    """Block-centre paths from the named starts (world, m), success flags, video frames."""
    paths, ok, frames = [], [], []
    for name in STARTS:
        ep, path, film_frames = play_episode(env, policy, options={"start": name}, film=film,
                                             frame_stride=VIDEO_STRIDE)
        paths.append(path)
        ok.append(ep.success)
        if film_frames:
            frames += label_frames(film_frames, f"start {name}: {'inserted' if ep.success else 'not inserted'}")
    return paths, ok, frames


def fresh_starts(env, n: int, fresh_seed: int, seed: int, iterations: int, starts: int, validation: int):
    """n starts from the env's start distribution with default_rng(fresh_seed), checked apart
    from every training iteration's K starts and the validation starts of the run (seed)."""
    fresh = env.draw_starts(np.random.default_rng(fresh_seed), n)
    seen = [iteration_starts(env, seed, k, starts) for k in range(iterations)]
    if validation:
        seen.append(validation_starts(env, seed, validation))
    seen = np.concatenate(seen)
    shared = np.isclose(fresh[:, None, :], seen[None, :, :], rtol=0.0, atol=1e-12).all(axis=2).any(axis=1)
    if shared.any():
        raise ValueError(f"--fresh-seed {fresh_seed}: {int(shared.sum())} of its {n} starts are starts the run's "
                         f"training or validation drew (seed {seed}); choose another --fresh-seed")
    return fresh


def batched_success(env, policy, starts) -> np.ndarray:
    """(M,) success of ``policy`` from each start (one batched rollout, the training's code)."""
    pop = prepare_population(policy, policy.get_params()[None], env.dim, TASK)
    return np.asarray(rollout_starts(env, pop, starts, threads=2).success, dtype=bool)


def films_of(ok: np.ndarray, count: int) -> list[int]:
    """Indices of the fresh starts to film: failures first (up to half of ``count``, at
    least one when there is one), then successes, in draw order; fewer when there are fewer."""
    fail, win = list(np.flatnonzero(~ok)), list(np.flatnonzero(ok))
    n_fail = min(len(fail), max(1, count // 2) if count else 0)
    picks = fail[:n_fail] + win[:count - n_fail]
    picks += fail[n_fail:n_fail + count - len(picks)]
    return sorted(int(i) for i in picks)


def percent(ok) -> str:
    ok = np.asarray(ok, dtype=bool)
    return f"{100 * ok.mean():.1f} % ({int(ok.sum())}/{ok.size})"


def yes_no(ok) -> str:
    return ", ".join(f"{name} {'yes' if s else 'no'}" for name, s in zip(STARTS, ok))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=100, help="CEM iterations (the train command's default)")
    ap.add_argument("--fresh", type=int, default=FRESH, help="fresh starts to measure the deliverable on")
    ap.add_argument("--fresh-seed", type=int, default=FRESH_SEED, help="seeds default_rng of the fresh starts")
    ap.add_argument("--film-fresh", type=int, default=4, help="fresh starts in the video (failures first)")
    ap.add_argument("--no-video", action="store_true", help="skip the video")
    args = ap.parse_args(argv)
    for name in ("fresh", "iterations"):
        if getattr(args, name) < 1:
            ap.error(f"--{name}: expected an integer >= 1, got {getattr(args, name)}")
    if args.film_fresh < 0:
        ap.error(f"--film-fresh: expected an integer >= 0, got {args.film_fresh}")
    os.makedirs(args.out, exist_ok=True)
    run_dir = os.path.join(args.out, "run")

    t0 = time.perf_counter()
    settings = command_train_arguments(TASK, ["--iterations", args.iterations])
    cem, K, V = settings["optimizer"], settings["starts"], settings["validation"]
    sigma = settings["task_kwargs"]["start_noise"]

    env = make_task(TASK, settings["task_kwargs"], render_mode=None if args.no_video else "rgb_array",
                    render_size=(320, 320))
    try:  # before training: a fresh-start seed that a training or validation draw shares is refused
        fresh = fresh_starts(env, args.fresh, args.fresh_seed, args.seed, args.iterations, K, V)
    except ValueError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        env.close()
        return 2

    def progress(row, total):
        if row["iteration"] % 10 == 9 or row["iteration"] == total - 1:
            val = row.get("validation_success_rate")
            print(f"  iteration {row['iteration'] + 1:3d}/{total}: mean-policy return {row['mean_policy_return']:9.1f}, "
                  f"sample success {row['success_rate']:.2f}"
                  + ("" if val is None else f", mean's validation success {val:.2f}"), flush=True)

    print(f"training the default block policy of `es-impedance train {TASK}` (seed {args.seed}, {args.iterations} "
          f"iterations): CEM {cem.num_samples} samples, {cem.num_elites} elites, std floor {cem.min_std:g}; "
          f"K = {K} starts per sample, start noise {sigma:g} m, {V} validation starts", flush=True)
    try:
        result = train(run_dir, TASK, seed=args.seed, progress=progress, **settings)
    except ESImpedanceError as exc:  # e.g. OUT/run holds an earlier demo's run of other settings
        print(f"demo: error: {exc}\n(remove {run_dir} or give another --out)", file=sys.stderr)
        env.close()
        return 2
    print(f"trained in {time.perf_counter() - t0:.1f} s", flush=True)

    _, policy, checkpoint = load_run_policy(run_dir, "deliverable")
    final = load_run_policy(run_dir, "final")[1]
    validated_at = (result.validated_evaluation.get("validation") or {}).get("iteration")
    what = (f"the validated mean (the CEM mean of iteration {validated_at}, best on the {V} validation starts)"
            if checkpoint == "validated" else "the final CEM mean")
    print(f"deliverable: {checkpoint}.safetensors, {what}")
    cert = verify.certify(policy, seed=args.seed)
    print(cert)
    with open(os.path.join(args.out, "certificate.json"), "w") as fh:
        fh.write(cert.to_json())

    fresh_ok = batched_success(env, policy, fresh)
    final_fresh_ok = batched_success(env, final, fresh)

    initial = make_policy(TASK, seed=args.seed)
    paths0, ok0, _ = named_rollouts(env, initial)
    t_video = time.perf_counter()
    film = not args.no_video
    paths1, ok1, frames = named_rollouts(env, policy, film=film)
    final_named = named_rollouts(env, final)[1]
    filmed, film_paths, film_ok = films_of(fresh_ok, args.film_fresh), [], []
    for i in filmed:
        ep, path, film_frames = play_episode(env, policy, options={"start": fresh[i]}, film=film,
                                             frame_stride=VIDEO_STRIDE)
        film_paths.append(path)
        film_ok.append(ep.success)
        if ep.success != fresh_ok[i]:  # the gymnasium episode and the batched rollout are the same law
            print(f"warning: fresh start {i}: the gymnasium episode {'inserted' if ep.success else 'did not insert'}, "
                  "the batched rollout did not agree", file=sys.stderr)
        if film_frames:
            x, y = fresh[i]
            frames += label_frames(film_frames, f"fresh start {i + 1}/{args.fresh} ({x:.2f}, {y:.2f}) m: "
                                                f"{'inserted' if ep.success else 'NOT inserted'}")

    fig, axes = plt.subplots(1, 3, figsize=(18, 5.4))
    note = "\nwhite: inserted, red: not"
    draw_potential(axes[0], initial, env, TASK, paths0, ok0, "Iteration 0 (initial policy), named starts" + note)
    label = "validated mean" + ("" if validated_at is None else f" (iteration {validated_at})") \
        if checkpoint == "validated" else "final mean"
    draw_potential(axes[1], policy, env, TASK, paths1 + film_paths, ok1 + film_ok,
                   f"Deliverable, {label}: inserts from\n{100 * fresh_ok.mean():.1f} % of {args.fresh} fresh starts "
                   f"(dots; crosses: failed), {sum(ok1)}/3 named" + note)
    axes[1].plot(*fresh[fresh_ok].T, ".", color="w", ms=2.5, alpha=0.8)
    axes[1].plot(*fresh[~fresh_ok].T, "x", color="tab:red", ms=4)
    draw_learning_curve(axes[2], result.rows)
    if validated_at is not None:
        axes[2].axvline(validated_at + 1, color="k", ls=":", lw=1)
    axes[2].set_title(f"Learning curve (K = {K} starts per sample, sigma {sigma:g} m)\ndotted: the validated mean")
    fig.tight_layout()
    png = os.path.join(args.out, "demo.png")
    fig.savefig(png, dpi=100)
    plt.close(fig)
    if frames:
        from es_impedance.learn.video import write_video

        fps = 1.0 / (VIDEO_STRIDE * env.config.timestep * env.config.frame_skip)
        video = write_video(os.path.join(args.out, "demo.mp4"), frames, fps)
        print(f"wrote {video}: the deliverable from the three named starts and {len(filmed)} fresh starts "
              f"({sum(not s for s in film_ok)} failed; {len(frames)} frames, {fps:g} fps; "
              f"rendered and encoded in {time.perf_counter() - t_video:.1f} s)")
    env.close()

    report = {
        "task": TASK, "seed": args.seed, "iterations": args.iterations, "deliverable": checkpoint,
        "validated_iteration": validated_at, "certificate_ok": bool(cert.ok),
        "fresh": {"n": args.fresh, "default_rng": args.fresh_seed, "sigma_m": sigma, "starts": fresh.tolist(),
                  "success": fresh_ok.tolist(), "final_mean_success": final_fresh_ok.tolist()},
        "named": {"starts": list(STARTS), "success": [bool(s) for s in ok1],
                  "final_mean_success": [bool(s) for s in final_named]},
        "filmed_fresh": filmed,
    }
    with open(os.path.join(args.out, "report.json"), "w") as fh:
        json.dump(report, fh, indent=1)
    print(f"final CEM mean: inserts from {percent(final_fresh_ok)} of the fresh starts, named starts: "
          f"{yes_no(final_named)}")
    print(f"deliverable ({checkpoint}.safetensors) inserts from {percent(fresh_ok)} of {args.fresh} fresh starts "
          f"(sigma {sigma:g} m, default_rng({args.fresh_seed}); none seen in training) and from {sum(ok1)}/3 named "
          f"starts ({yes_no(ok1)}); wrote {png}")
    return 0 if cert.ok else 1


if __name__ == "__main__":
    sys.exit(main())
