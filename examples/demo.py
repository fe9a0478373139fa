"""The main job on a built-in default: train an ES policy on the paper's 2-D block
insertion with CEM, certify it, plot it.

    python examples/demo.py [--out out/demo] [--seed 0] [--iterations 100]

1. Trains ESPolicy(2, (16, 16), (8, 8)) (559 parameters) on Block2DInsertion with the
   paper's CEM (15 samples, 3 elites, 100 iterations; initial std 0.25) into OUT/run
   (resumable; logs, best and final policies as .safetensors).
2. Certifies the final policy with ``verify.certify`` and prints the certificate
   (JSON in OUT/certificate.json).
3. Writes OUT/demo.png: the learned shaped potential V_d over the workspace with the slot
   walls and closed-loop block paths from three starts, for the initial policy
   (iteration 0) and the trained one; and the learning curve (return and success of the
   CEM mean policy per iteration).
4. Writes OUT/demo.mp4 (OUT/demo.gif without imageio-ffmpeg): the trained policy from the
   three starts, rendered offscreen by MuJoCo (real time, 6 s; MUJOCO_GL=egl is chosen
   when there is no display), and prints from how many of them it inserts. ``--no-video``
   skips the video.
Exits 1 when the certificate fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from es_impedance.envs.render import ensure_headless_gl  # noqa: E402

ensure_headless_gl()  # offscreen MuJoCo (MUJOCO_GL=egl) without a display: before mujoco is imported

import es_impedance as es  # noqa: E402
import verify  # noqa: E402
from es_impedance.learn import make_policy, make_task, train  # noqa: E402
from es_impedance.learn.evaluate import play_episode  # noqa: E402
from es_impedance.learn.plots import draw_learning_curve, draw_potential  # noqa: E402
from es_impedance.learn.video import label_frames  # noqa: E402

STARTS = ("default", "upper_left", "right")
VIDEO_STRIDE = 4  # policy steps per frame: 25 fps of the 100 Hz block task, real time (keeps make demo fast)


def rollouts(env, policy, film=False):
    """Block-centre paths from the three starts (world, m), success flags, video frames."""
    paths, ok, frames = [], [], []
    for name in STARTS:
        ep, path, film_frames = play_episode(env, policy, options={"start": name}, film=film,
                                             frame_stride=VIDEO_STRIDE)
        paths.append(path)
        ok.append(ep.success)
        if film_frames:
            frames += label_frames(film_frames, f"start {name}: {'inserted' if ep.success else 'not inserted'}")
    return paths, ok, frames


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo", help="output folder")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--no-video", action="store_true", help="skip the video")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    t0 = time.perf_counter()

    def progress(row, total):
        if row["iteration"] % 10 == 9 or row["iteration"] == total - 1:
            print(f"  iteration {row['iteration'] + 1:3d}/{total}: mean-policy return "
                  f"{row['mean_policy_return']:9.1f}, sample success {row['success_rate']:.2f}")

    print(f"training ES-CEM on the 2-D block insertion (seed {args.seed}, {args.iterations} iterations)")
    result = train(os.path.join(args.out, "run"), "block2d", seed=args.seed, iterations=args.iterations, progress=progress)
    print(f"trained in {time.perf_counter() - t0:.1f} s; final mean policy: {result.final_evaluation}")

    policy = es.load_policy(os.path.join(args.out, "run", "final.safetensors"))
    cert = verify.certify(policy, seed=args.seed)
    print(cert)
    with open(os.path.join(args.out, "certificate.json"), "w") as fh:
        fh.write(cert.to_json())

    env = make_task("block2d", render_mode=None if args.no_video else "rgb_array", render_size=(320, 320))
    initial = make_policy("block2d", seed=args.seed)
    paths0, ok0, _ = rollouts(env, initial)
    t_video = time.perf_counter()
    paths1, ok1, frames = rollouts(env, policy, film=not args.no_video)
    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    note = "\nwhite: inserted, red: not (trained from (0.4, -0.7))"
    draw_potential(axes[0], initial, env, "block2d", paths0, ok0, "Iteration 0 (initial policy)" + note)
    draw_potential(axes[1], policy, env, "block2d", paths1, ok1, f"After {args.iterations} CEM iterations" + note)
    draw_learning_curve(axes[2], result.rows)
    axes[2].set_title("Learning curve (start (0.4, -0.7))")
    fig.tight_layout()
    png = os.path.join(args.out, "demo.png")
    fig.savefig(png, dpi=100)
    plt.close(fig)
    if frames:
        from es_impedance.learn.video import write_video

        fps = 1.0 / (VIDEO_STRIDE * env.config.timestep * env.config.frame_skip)
        video = write_video(os.path.join(args.out, "demo.mp4"), frames, fps)
        print(f"wrote {video}: the trained policy from the three starts ({len(frames)} frames, {fps:g} fps; "
              f"rendered and encoded in {time.perf_counter() - t_video:.1f} s)")
    env.close()
    print(f"trained policy inserts from {sum(ok1)}/3 starts ({', '.join(STARTS)}); wrote {png}")
    return 0 if cert.ok else 1


if __name__ == "__main__":
    sys.exit(main())
