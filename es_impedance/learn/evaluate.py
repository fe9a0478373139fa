"""Evaluate a training run on fresh starts, and watch it (``es-impedance eval RUN_DIR``).

    ev, paths, frames = evaluate_run("runs/block_s0", starts=20, start_noise=0.05, video_episodes=2)
    print(ev.success_rate, ev.mean_max_depth, ev.mean_return); ev.to_json()

The run's task is rebuilt from its run.json (task, task settings, policy sizes) and the
checkpoint ("deliverable", the default: "validated" for a run trained with validation,
else "final"; "final": the final CEM mean; "validated": the CEM mean that scored best on
the run's validation starts; "best": the best single sample; or a policy file) is played
through the gymnasium API, one episode per start:
``u = policy.action(x, xdot)`` at every policy step, exactly the law the batched training
rollouts evaluate.

Starts. ``start_noise`` = sigma overrides the run's start distribution (the task's
``noise_field``: block2d m per axis around its start(s), ``start_noise``; peg rad of joint
noise around its start posture, ``initial_joint_noise``); None keeps the run's own. Episode k resets with
``reset(seed=seed + k)`` (``seed`` default 1000000: draws that no training iteration uses), so
an evaluation is reproducible. Without noise and with one start every episode would be the
same: the nominal start is evaluated once.

Reported per episode and as means: return, success (the task's default criterion, the
paper's insertion depth), the largest insertion depth (m) and the final distance to the
goal (m).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..envs.registration import scene_refusal, task_specs
from ..exceptions import InvalidInputError

__all__ = ["EpisodeResult", "RunEvaluation", "evaluate_run", "eval_progress_line", "load_run_policy", "play_episode", "read_run_config"]

DEFAULT_SEED = 1_000_000


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluation episode: its reset seed, the controlled point's start (world, m), the
    return, success, the largest insertion depth (m), the final distance to the goal (m)
    and the number of steps an actuator limit clipped."""

    seed: int
    start: tuple
    ret: float
    success: bool
    max_depth: float
    final_distance: float
    clipped_steps: int


@dataclass(frozen=True)
class RunEvaluation:
    """An evaluation of one checkpoint of a run (JSON round trip: ``from_dict(to_dict())``)."""

    run: str
    checkpoint: str
    task: str
    start_noise: float
    noise_units: str
    seed: int
    episodes: tuple = field(default_factory=tuple)

    @property
    def n(self) -> int:
        return len(self.episodes)

    @property
    def success_rate(self) -> float:
        return float(np.mean([e.success for e in self.episodes]))

    @property
    def mean_return(self) -> float:
        return float(np.mean([e.ret for e in self.episodes]))

    @property
    def mean_max_depth(self) -> float:
        return float(np.mean([e.max_depth for e in self.episodes]))

    @property
    def mean_final_distance(self) -> float:
        return float(np.mean([e.final_distance for e in self.episodes]))

    def summary(self) -> dict:
        return {"episodes": self.n, "success_rate": self.success_rate, "mean_return": self.mean_return,
                "mean_max_depth": self.mean_max_depth, "mean_final_distance": self.mean_final_distance}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["episodes"] = [asdict(e) for e in self.episodes]
        d["summary"] = self.summary()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RunEvaluation":
        d = {k: v for k, v in d.items() if k != "summary"}
        eps = tuple(EpisodeResult(**{**e, "start": tuple(e["start"])}) for e in d.pop("episodes"))
        return cls(**d, episodes=eps)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    def line(self) -> str:
        """A one-line human summary."""
        k = sum(e.success for e in self.episodes)
        noise = (f"{self.n} starts drawn with sigma {self.start_noise:g} {self.noise_units} (seeds {self.seed}..)"
                 if self.start_noise else "the nominal start")
        return (f"{self.task} {self.checkpoint}: success {k}/{self.n} ({100 * self.success_rate:.0f} %), "
                f"max depth mean {1000 * self.mean_max_depth:.1f} mm, final distance mean "
                f"{1000 * self.mean_final_distance:.1f} mm, return mean {self.mean_return:.1f}; {noise}")


def read_run_config(run_dir: Path) -> dict:
    """The ``config`` of a run's run.json, with the defaults of fields it predates."""
    path = run_dir / "run.json"
    if not run_dir.is_dir():
        raise InvalidInputError(f"run_dir: {run_dir} is not a directory")
    try:
        stored = json.loads(path.read_text())
        config = stored["config"]
        if stored.get("format") != "es_impedance.train" or not isinstance(config, dict):
            raise ValueError("not a training run")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"run_dir: {run_dir} is not a training run (run.json: {exc})") from None
    from .run_config import TrainConfig

    return {**TrainConfig.defaults(), **config}  # a run.json written before some of the fields existed


def default_frame_stride(env) -> int:
    """Policy steps per video frame for about 50 frames per simulated second."""
    return max(1, int(round(1.0 / (50.0 * env.config.timestep * env.config.frame_skip))))


def play_episode(env, policy, *, seed=None, options=None, film: bool = False, frame_stride: int = 1):
    """One gymnasium episode of ``policy`` on a task env: ``u = policy.action(x, xdot)`` each
    policy step until the episode ends. Returns (EpisodeResult, path (T + 1, dim) world
    positions (m) of the controlled point, frames: a list of RGB arrays, the reset state
    and every ``frame_stride``-th step (and the last), when ``film``; the env must then have
    ``render_mode="rgb_array"``)."""
    d = env.dim
    goal = np.asarray(env.goal_point, dtype=float)  # the controlled point's goal (the peg's control frame, the block's centre)
    obs, info = env.reset(seed=seed, options=options)
    path = [np.asarray(obs[:d], dtype=float) + goal]
    frames = [env.render()] if film else []
    ret, t, done = 0.0, 0, False
    while not done:
        u = policy.action(np.asarray(obs[:d], dtype=np.float64), np.asarray(obs[d:], dtype=np.float64))
        obs, r, terminated, truncated, info = env.step(u)
        ret += r
        t += 1
        done = terminated or truncated
        path.append(np.asarray(obs[:d], dtype=float) + goal)
        if film and (t % frame_stride == 0 or done):
            frames.append(env.render())
    ep = EpisodeResult(
        seed=-1 if seed is None else int(seed), start=tuple(float(v) for v in path[0]), ret=float(ret),
        success=bool(info["success"]), max_depth=float(info["max_insertion_depth"]),
        final_distance=float(info["distance"]), clipped_steps=int(info["clipped_steps"]),
    )
    return ep, np.array(path), frames


CHECKPOINTS = ("deliverable", "final", "validated", "best")


def load_run_policy(run_dir, checkpoint: str = "deliverable"):
    """(run config dict, ESPolicy, checkpoint label) for ``checkpoint`` "deliverable"
    (module docstring), "final", "validated", "best" or a policy file path."""
    from ..policy.files import load_policy

    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    if checkpoint == "deliverable":
        checkpoint = "validated" if config["validation"] else "final"
    if checkpoint in CHECKPOINTS:
        if checkpoint == "validated" and not config["validation"]:
            raise InvalidInputError(f"checkpoint: the run {run_dir} was trained without validation (--validation 0): "
                                    "it has no validated.safetensors; use final or best")
        path = run_dir / f"{checkpoint}.safetensors"
        if not path.exists():
            hint = ("the run has not finished: resume it (run the same train command) or use --checkpoint best"
                    if checkpoint == "final" else "the run has not completed an iteration yet")
            raise InvalidInputError(f"checkpoint: {path} does not exist ({hint})")
    else:
        path = Path(checkpoint)
        if not path.is_file():
            raise InvalidInputError(f"checkpoint: expected one of {CHECKPOINTS} or a policy file, got {checkpoint!r}")
    policy = load_policy(path)
    return config, policy, checkpoint if checkpoint in CHECKPOINTS else str(path)


def evaluate_run(run_dir, *, checkpoint: str = "deliverable", starts: int = 20, start_noise: float | None = None,
                 seed: int = DEFAULT_SEED, video_episodes: int = 0, render_size=(320, 320),
                 frame_stride: int | None = None, progress=None, progress_every: int = 5, **scene):
    """Evaluate a run's checkpoint (module docstring).

    Returns (RunEvaluation, paths, (frames, fps)): paths, one (T + 1, dim) array of world
    positions (m) of the controlled point per episode; frames, RGB (H, W, 3) uint8 of the
    first ``video_episodes`` episodes, one per ``frame_stride`` policy steps (default: about
    50 frames per simulated second, at most one per step); fps, the frame rate that plays
    them in real time. ``scene``: at most one keyword, the task's scene variants
    (:class:`~es_impedance.envs.registration.SceneVariants`; the peg: ``hole`` None = the run's
    own scene, "sim" = the authors' square hole, "physical" =
    :data:`~es_impedance.envs.peg_scene.PHYSICAL_HOLE`).

    ``progress``: None or a callable ``progress(done, total, inserted, elapsed_s)``, called
    after every ``progress_every`` episodes and after the last one (``es-impedance eval``
    prints it on stderr, :func:`eval_progress_line`).
    """
    from .tasks import make_task, task_spec

    if progress is not None and not callable(progress):
        raise InvalidInputError(f"progress: expected None or a callable (done, total, inserted, elapsed_s), got {progress!r}")
    for name, v, low in (("starts", starts, 1), ("video_episodes", video_episodes, 0), ("seed", seed, 0),
                         ("progress_every", progress_every, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise InvalidInputError(f"{name}: expected an integer >= {low}, got {v!r}")
    if frame_stride is not None and (isinstance(frame_stride, bool) or not isinstance(frame_stride, (int, np.integer))
                                     or frame_stride < 1):
        raise InvalidInputError(f"frame_stride: expected an integer >= 1, got {frame_stride!r}")
    if start_noise is not None and (isinstance(start_noise, bool) or not isinstance(start_noise, (int, float))
                                    or not math.isfinite(start_noise) or start_noise < 0):
        raise InvalidInputError(f"start_noise: expected a finite number >= 0, got {start_noise!r}")
    variant = _scene_variant(scene)
    config, policy, label = load_run_policy(run_dir, checkpoint)
    task = config["task"]
    spec = task_spec(task)
    kwargs = dict(config.get("task_kwargs") or {})
    if variant is not None:
        option, name = variant
        if spec.scenes is None or spec.scenes.option != option:
            raise InvalidInputError(f"{scene_refusal(option)}, this run is {task!r}")
        kwargs = spec.scenes.kwargs(kwargs, name)
    if start_noise is not None:
        kwargs[spec.noise_field] = float(start_noise)
    noise = float(kwargs.get(spec.noise_field, 0.0))
    env_options = {}
    if video_episodes:
        env_options = {"render_mode": "rgb_array", "render_size": tuple(render_size)}
    env = make_task(task, kwargs, **env_options)
    if policy.dim != env.dim:
        raise InvalidInputError(f"checkpoint: a policy of dim {policy.dim} cannot drive the {task} task (dim {env.dim})")
    single = env.nominal_starts().shape[0] == 1
    n = starts if (noise or not single) else 1
    dt = env.config.timestep * env.config.frame_skip
    stride = frame_stride or default_frame_stride(env)
    episodes, paths, frames = [], [], []
    began = time.perf_counter()
    for k in range(n):
        ep, path, film = play_episode(env, policy, seed=seed + k, film=k < video_episodes, frame_stride=stride)
        episodes.append(ep)
        paths.append(path)
        if progress is not None and ((k + 1) % progress_every == 0 or k + 1 == n):
            progress(k + 1, n, sum(e.success for e in episodes), time.perf_counter() - began)
        if film:
            from .video import label_frames

            frames += label_frames(film, f"episode {k + 1}/{n} (seed {seed + k}): "
                                         f"{'inserted' if ep.success else 'not inserted'}")
    env.close()
    ev = RunEvaluation(run=str(run_dir), checkpoint=label, task=task, start_noise=noise, noise_units=spec.noise_unit,
                       seed=int(seed), episodes=tuple(episodes))
    return ev, paths, (frames, 1.0 / (stride * dt))


def eval_progress_line(done: int, total: int, inserted: int, elapsed: float) -> str:
    """One progress line of an evaluation: "eval: 5/20 episodes, 4 inserted (12.3 s elapsed)"."""
    return f"eval: {done}/{total} episodes, {inserted} inserted ({elapsed:.1f} s elapsed)"


def _scene_variant(scene: dict):
    """(option, name) of evaluate_run's scene keyword, or None (the run's own scene)."""
    options = {s.scenes.option: s.scenes for s in task_specs() if s.scenes is not None}
    unknown = sorted(set(scene) - set(options))
    if unknown:
        raise TypeError(f"evaluate_run() got an unexpected keyword argument {unknown[0]!r} (scene variants: "
                        f"{sorted(options)})")
    given = [(k, v) for k, v in scene.items() if v is not None]
    if len(given) > 1:
        raise InvalidInputError(f"scene: expected at most one scene variant, got {dict(given)}")
    if given and given[0][1] not in options[given[0][0]].names:
        option, name = given[0]
        raise InvalidInputError(f"{option}: expected None or one of {options[option].names}, got {name!r}")
    return given[0] if given else None
