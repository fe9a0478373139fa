"""`es-impedance eval`: a run's checkpoint played through the gymnasium API equals the batched
training rollout, fresh starts are reproducible per seed, the evaluation round-trips JSON,
the video (MP4 via imageio-ffmpeg, GIF without it) and the plot are written, bad input is
refused before any episode runs."""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np
import pytest

import es_impedance as es
from es_impedance.cli import main
from es_impedance.exceptions import InvalidInputError
from es_impedance.learn import make_task, train
from es_impedance.learn.evaluate import RunEvaluation, evaluate_run
from es_impedance.learn.video import write_video


@pytest.fixture(scope="module")
def block_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "block"
    train(out, "block2d", seed=0, iterations=2, task_kwargs={"horizon": 60})
    return out


@pytest.fixture(scope="module")
def peg_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "peg"
    train(out, "peg", seed=0, iterations=1, task_kwargs={"horizon": 6},
          cem=es.learn.CEMConfig(num_samples=3, num_elites=2, iterations=1, init_std=0.2))
    return out


def test_eval_equals_the_batched_training_rollout(block_run, peg_run):
    for run, task, kwargs in ((block_run, "block2d", {"horizon": 60}), (peg_run, "peg", {"horizon": 6})):
        ev, paths, _ = evaluate_run(run)
        assert ev.n == 1  # no start noise: the nominal start, once
        policy = es.load_policy(run / "final.safetensors")
        ref = make_task(task, kwargs).rollout_population(policy, policy.get_params()[None], record=True)
        ep = ev.episodes[0]
        assert ep.ret == pytest.approx(float(ref.returns[0]), rel=1e-10)
        assert ep.success == bool(ref.success[0]) and ep.max_depth == pytest.approx(float(ref.max_depth[0]), abs=1e-12)
        assert ep.final_distance == pytest.approx(float(ref.final_distance[0]), rel=1e-9)
        assert paths[0].shape == (kwargs["horizon"] + 1, policy.dim)


def test_fresh_starts_are_reproducible_and_round_trip_json(peg_run):
    a, pa, _ = evaluate_run(peg_run, starts=3, start_noise=0.03)
    b, pb, _ = evaluate_run(peg_run, starts=3, start_noise=0.03)
    c, _, _ = evaluate_run(peg_run, starts=3, start_noise=0.03, seed=7)
    assert a.n == 3 and a.to_dict() == b.to_dict()
    starts = [e.start for e in a.episodes]
    assert len(set(starts)) == 3  # three different draws
    assert [e.start for e in c.episodes] != starts  # another seed, other starts
    np.testing.assert_array_equal(pa[2], pb[2])
    again = RunEvaluation.from_dict(json.loads(a.to_json()))
    assert again == a and again.summary() == a.summary()
    assert a.start_noise == 0.03 and a.noise_units == "rad" and 0.0 <= a.success_rate <= 1.0


def test_block_fresh_starts_come_from_the_start_noise(block_run):
    ev, paths, _ = evaluate_run(block_run, starts=4, start_noise=0.05)
    starts = np.array([e.start for e in ev.episodes])
    assert ev.n == 4 and ev.noise_units == "m" and len({tuple(p) for p in starts}) == 4
    assert np.abs(starts - np.array([0.4, -0.7])).max() < 0.3  # around the nominal start
    assert all(np.array_equal(p[0], s) for p, s in zip(paths, starts))


def test_cli_eval_writes_the_video_plot_and_json(block_run, tmp_path, capsys):
    import imageio_ffmpeg

    mp4, png, js = tmp_path / "ev.mp4", tmp_path / "ev.png", tmp_path / "ev.json"
    rc = main(["eval", str(block_run), "--video", str(mp4), "--video-episodes", "1", "--width", "96", "--height", "64",
               "--plot", str(png), "--json", str(js)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "success 1/1" in out or "success 0/1" in out
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(reader)
    frames = [np.frombuffer(f, dtype=np.uint8) for f in reader]
    assert meta["size"] == (96, 64) and len(frames) == 60 // 2 + 1  # reset + every 2nd of 60 steps (50 fps)
    assert np.std(frames[0]) > 5 and not np.array_equal(frames[0], frames[-1])  # the block moved
    assert png.stat().st_size > 10_000
    ev = RunEvaluation.from_dict(json.loads(js.read_text()))
    assert ev.task == "block2d" and ev.checkpoint == "final" and ev.n == 1


def test_progress_is_reported_per_batch_and_on_stderr(block_run, capsys):
    """evaluate_run calls progress after every progress_every episodes and after the last;
    the counts are the episodes' own; `es-impedance eval` prints the lines on stderr."""
    calls = []
    ev, _, _ = evaluate_run(block_run, starts=7, start_noise=0.05, progress=lambda *a: calls.append(a),
                            progress_every=3)
    assert [c[:2] for c in calls] == [(3, 7), (6, 7), (7, 7)]
    assert calls[-1][2] == sum(e.success for e in ev.episodes)
    assert all(b[3] >= a[3] >= 0.0 for a, b in zip(calls, calls[1:]))
    with pytest.raises(InvalidInputError, match="progress"):
        evaluate_run(block_run, progress="yes")
    with pytest.raises(InvalidInputError, match="progress_every"):
        evaluate_run(block_run, progress_every=0)
    assert main(["eval", str(block_run), "--starts", "6", "--start-noise", "0.05"]) == 0
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.startswith("eval: ")]
    assert [ln.split(" episodes")[0] for ln in lines] == ["eval: 5/6", "eval: 6/6"], cap.err
    assert "eval:" not in cap.out


def test_without_ffmpeg_the_video_is_a_gif(tmp_path, monkeypatch):
    from PIL import Image

    frames = [np.full((32, 48, 3), 40 * i, dtype=np.uint8) for i in range(5)]
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # the package is not installed
    with pytest.warns(RuntimeWarning, match="imageio-ffmpeg"):
        path = write_video(tmp_path / "clip.mp4", frames, fps=10)
    assert path == tmp_path / "clip.gif" and not (tmp_path / "clip.mp4").exists()
    with Image.open(path) as gif:
        assert gif.n_frames == 5 and gif.size == (48, 32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert write_video(tmp_path / "b.gif", frames, fps=10) == tmp_path / "b.gif"


def test_bad_video_input_is_refused(tmp_path):
    good = np.zeros((8, 8, 3), dtype=np.uint8)
    for frames, fps, path, named in (([good, np.zeros((8, 9, 3), np.uint8)], 10, "a.mp4", "frames\\[1\\]"),
                                     ([], 10, "a.mp4", "frames"), ([good], 0, "a.mp4", "fps"),
                                     ([good], 10, "a.avi", "video"), ([good.astype(float)], 10, "a.gif", "frames")):
        with pytest.raises(InvalidInputError, match=named):
            write_video(tmp_path / path, frames, fps)
    with pytest.raises(InvalidInputError, match="folder"):
        write_video(tmp_path / "nowhere" / "a.mp4", [good], 10)


def test_eval_refuses_bad_input_before_running(block_run, tmp_path, capsys):
    cases = [
        (["eval", str(tmp_path)], "not a training run"),
        (["eval", str(block_run), "--video", str(tmp_path / "v.avi")], "video"),
        (["eval", str(block_run), "--plot", str(tmp_path / "none" / "p.png")], "--plot"),
        (["eval", str(block_run), "--plot", str(tmp_path / "p.jpg")], "--plot"),
        (["eval", str(block_run), "--starts", "0"], "starts"),
        (["eval", str(block_run), "--start-noise", "-1"], "start_noise"),
        (["eval", str(block_run), "--checkpoint", str(tmp_path / "x.safetensors")], "checkpoint"),
    ]
    for argv, named in cases:
        assert main(argv) == 2, argv
        assert named in capsys.readouterr().err, argv
    assert list(tmp_path.iterdir()) == []  # nothing written
    unfinished = tmp_path / "unfinished"
    train(unfinished, "block2d", iterations=2, stop_after=1, task_kwargs={"horizon": 10})
    assert main(["eval", str(unfinished)]) == 2
    assert "--checkpoint best" in capsys.readouterr().err
    assert main(["eval", str(unfinished), "--checkpoint", "best"]) == 0
