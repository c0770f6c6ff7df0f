"""Pictures of table tennis strokes: paper Fig. 3 (the robot at several instants) and an animation.

* :func:`draw_strokes` — one row per stroke, one 3-D panel per instant: the table and net, the robot
  (base column, arm, racket face and its normal), the ball at that instant and its whole path;
* :func:`animate_strokes` — a GIF, one panel per stroke, the robot and the ball moving together;
* :func:`select_strokes` — which strokes of a policy to show: the initial backhand (the demonstration
  at the nominal ball) and two learned strokes (the backhand sub-policies with the largest gating
  mass, each at the context it is most responsible for), and for the animation, per target the
  learned stroke (a sub-policy's mean at one of the drawn contexts) that lands closest to it;
* :func:`draw_figures` — all of them into a folder (what ``ladips reproduce table-tennis`` writes);
* :func:`render_frames` — MuJoCo frames of the scene (:func:`~.mujoco_scene.scene_mjcf`: table, net,
  robot, racket, ball) with the ball's path and the targets, offscreen
  (:class:`~ladips.tasks.render.OffscreenRenderer`; ``ladips[mujoco]`` and a GL backend such as
  ``MUJOCO_GL=egl``);
* :func:`render_subpolicies` — what ``ladips render`` writes for table tennis: a picture per active
  sub-policy (the robot and racket at the hit, the ball's whole path) and a GIF of them all.

matplotlib's object-oriented API only (no pyplot state); the GIF is assembled with pillow (installed
with matplotlib); every file is written atomically.
"""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..._io import atomic_write_bytes, atomic_write_figure
from ..._validation import check_array, check_count, check_positive, check_rng
from ...policy import GaussianMixturePolicy
from .._mujoco import import_mujoco
from ..render import OffscreenRenderer, label_frame, write_gif, write_png
from .model import TableTennisModel
from .mujoco_scene import scene_mjcf
from .outcome import OUTCOMES

__all__ = [
    "MUJOCO_VIEW",
    "Stroke3D",
    "animate_strokes",
    "best_strokes",
    "describe_ball",
    "draw_figures",
    "draw_strokes",
    "render_frames",
    "render_stroke",
    "render_subpolicies",
    "select_strokes",
    "shown_time",
    "stroke_frames",
]

_VIEW = {"elev": 18.0, "azim": -120.0}

MUJOCO_VIEW = {"lookat": (0.0, -0.6, 0.8), "distance": 3.4, "azimuth": 35.0, "elevation": -40.0}
"""MuJoCo's free camera for :func:`render_frames`: the robot's half from behind its left side,
the net and the opponent's half beyond (m, degrees)."""
_RED = (0.85, 0.1, 0.1, 1.0)  # targets
_ORANGE = (1.0, 0.55, 0.1, 0.9)  # the ball's path
_WHITE = (235, 235, 235)  # captions, over the (black) sky


@dataclass(frozen=True)
class Stroke3D:
    """One rollout to draw.

    Attributes
    ----------
    label : str
        Row or panel title.
    times : array, shape (P,)
        Time grid of ``ball`` (s).
    ball : array, shape (P, 3)
        The ball's path.
    joints : array, shape (T, 9)
        The robot's joint path on the stroke's grid (T ≤ P, same step).
    hit_time : float
        NaN for a miss.
    landing : array, shape (2,)
        NaN where the ball did not land.
    """

    label: str
    times: np.ndarray
    ball: np.ndarray
    joints: np.ndarray
    hit_time: float
    landing: np.ndarray


_KEY = (  # (label, colour, line style, marker) of every artist of a panel, for the figure's key
    ("table (robot's half at y < 0)", "tab:green", "-", ""),
    ("net", "k", "-", ""),
    ("target (numbered)", "tab:red", "", "x"),
    ("ball's whole path", "0.55", "-", ""),
    ("landing of the return", "k", "", "o"),
    ("ball now", "tab:red", "", "o"),
    ("robot: base, shoulder, elbow, wrist, racket", "tab:blue", "-", "o"),
    ("racket rim", "tab:orange", "-", ""),
    ("base's path so far (on the floor)", "tab:purple", "-", ""),
)


def _key(fig: Any, *, top: float) -> None:
    """The key to the panels' markers, one row above them."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=c, ls=ls or "none", marker=m or "none", ms=4, label=label)
        for label, c, ls, m in _KEY
    ]
    fig.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, top),
        ncol=5,
        fontsize=6,
        frameon=False,
    )


def _arrival_x(task: TableTennisModel, velocities: np.ndarray) -> np.ndarray:
    """Where the incoming balls of initial velocities (n, 3) are at the arrival time, x (n,)."""
    launch = np.broadcast_to(task.launch_position, velocities.shape)
    steps = round(task.arrival_time / task.dt)
    return task.ball.fly(launch, velocities, steps, mode="incoming").position[:, 0]


def describe_ball(task: TableTennisModel, contexts: np.ndarray) -> list[str]:
    """Which ball a stroke plays, per context (n, dx): "ball to x = +0.12 m (v₀ = (…) m/s)"."""
    velocities = task.ball_velocities(contexts)
    return [
        f"ball to x = {x:+.2f} m (v₀ = ({v[0]:.2f}, {v[1]:.2f}, {v[2]:.2f}) m/s)"
        for x, v in zip(_arrival_x(task, velocities), velocities, strict=True)
    ]


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

    return Figure(figsize=(width, height))


def rollouts(
    task: TableTennisModel,
    contexts: np.ndarray,
    thetas: np.ndarray,
    components: np.ndarray,
    labels: list[str],
) -> list[Stroke3D]:
    """Simulate the strokes (contexts (n, 3), thetas (n, 9), components (n,)) with their paths."""
    _, d = task.evaluate_details(contexts, thetas, components, paths=True)
    out = []
    for i, label in enumerate(labels):
        path = d["ball_path"][i]
        moving = np.any(np.diff(path, axis=0) != 0, axis=1)
        end = int(np.flatnonzero(moving)[-1]) + 2 if moving.any() else path.shape[0]
        below = np.flatnonzero(path[:end, 2] < 0.0)  # a missed ball: stop at the floor
        end = int(below[0]) + 1 if below.size else end
        out.append(
            Stroke3D(
                label,
                d["times"][:end],
                path[:end],
                d["joint_positions"][i],
                float(d["hit_time"][i]),
                d["landing"][i],
            )
        )
    return out


def select_strokes(
    task: TableTennisModel, policy: GaussianMixturePolicy, rng: np.random.Generator, n: int = 400
) -> tuple[list[Stroke3D], list[Stroke3D]]:
    """The strokes of Fig. 3 and those of the animation (see the module docstring).

    Returns
    -------
    fig3 : list of Stroke3D
        The initial backhand and up to two learned strokes.
    animation : list of Stroke3D
        Per target the learned stroke landing closest to it (titles give the distance); if none
        lands a ball, the learned strokes of ``fig3``.
    """
    K = policy.n_components
    contexts = task.sample_contexts(n, rng)
    gating = policy.gating_probs(contexts)  # (n, K)
    mass = gating.mean(axis=0)
    strokes = task.stroke_of(np.arange(K))
    backhand = 1
    nominal = task.contexts_at(task.racket_start[None])
    demo = task.strokes[backhand].goal[None]
    chosen = [j for j in np.argsort(-mass) if strokes[j] == backhand and mass[j] >= 0.01][:2]
    if len(chosen) < 2:  # too few active backhand sub-policies: any stroke
        chosen += [j for j in np.argsort(-mass) if j not in chosen][: 2 - len(chosen)]
    best = np.argmax(gating, axis=0)
    x = np.concatenate([nominal, contexts[best[chosen]]])
    means = policy.means(contexts[best[chosen]])[np.arange(len(chosen)), chosen]
    th = np.concatenate([demo, means])
    comp = np.array([backhand, *chosen])
    balls = describe_ball(task, x)
    labels = [f"initial backhand (demonstration); {balls[0]}"] + [
        f"learned {task.strokes[strokes[j]].name}, sub-policy {j} (gating share {mass[j]:.2f}); "
        f"{ball}"
        for j, ball in zip(chosen, balls[1:], strict=True)
    ]
    fig3 = rollouts(task, x, th, comp, labels)
    # animation: every sub-policy's mean at every drawn context where it is likely to be chosen
    all_means = policy.means(contexts)  # (n, K, 9)
    ii, jj = np.nonzero(gating >= 0.2)
    _, d = task.evaluate_details(contexts[ii], all_means[ii, jj], jj)
    dist = np.linalg.norm(np.nan_to_num(d["landing"], nan=1e3)[:, None] - task.targets, axis=2)
    dist[~d["landed"]] = np.inf
    picks, labels = [], []
    for k in range(task.targets.shape[0]):
        if not np.isfinite(dist[:, k]).any():
            continue
        i = int(np.argmin(dist[:, k]))
        picks.append(i)
        labels.append(
            f"sub-policy {jj[i]} ({task.strokes[strokes[jj[i]]].name})\n"
            f"{describe_ball(task, contexts[ii[i]][None])[0]}\n"
            f"lands {dist[i, k]:.2f} m from target {k + 1}"
        )
    if not picks:  # no learned stroke lands a ball yet: animate Fig. 3's learned strokes
        return fig3, fig3[1:]
    pick = np.array(picks, dtype=np.int64)
    anim = rollouts(task, contexts[ii[pick]], all_means[ii[pick], jj[pick]], jj[pick], labels)
    return fig3, anim


class _Panel:
    """The artists of one 3-D panel: static scene, robot and ball, updated per instant."""

    def __init__(
        self,
        ax: Any,
        task: TableTennisModel,
        stroke: Stroke3D,
        *,
        trail: bool,
        ylim: tuple[float, float] = (-2.6, 1.4),
        zoom: float = 1.0,
    ) -> None:
        self.ax, self.task, self.stroke = ax, task, stroke
        ph = task.ball
        hw, hl, h = ph.table_width / 2, ph.table_length / 2, ph.table_height
        ax.plot([-hw, hw, hw, -hw, -hw], [-hl, -hl, hl, hl, -hl], [h] * 5, color="tab:green")
        ax.plot([0, 0], [-hl, hl], [h, h], color="tab:green", lw=0.5)
        nw, top = hw + ph.net_overhang, h + ph.net_height
        ax.plot([-nw, nw, nw, -nw, -nw], [0] * 5, [h, h, top, top, h], color="k", lw=1)
        for k, t in enumerate(task.targets):
            ax.scatter([t[0]], [t[1]], [h], color="tab:red", marker="x", s=30)
            ax.text(t[0], t[1], h + 0.05, str(k + 1), color="tab:red", fontsize=7)
        ax.plot(*stroke.ball.T, color="0.55", lw=0.8)
        if np.all(np.isfinite(stroke.landing)):
            ax.scatter([stroke.landing[0]], [stroke.landing[1]], [h], color="k", marker="o", s=12)
        (self.arm,) = ax.plot([], [], [], "-o", color="tab:blue", lw=2.5, ms=3)
        (self.column,) = ax.plot([], [], [], "-", color="tab:blue", lw=1.0, alpha=0.6)
        (self.rim,) = ax.plot([], [], [], "-", color="tab:orange", lw=1.5)
        (self.ball,) = ax.plot([], [], [], "o", color="tab:red", ms=4)
        (self.base_track,) = ax.plot([], [], [], "-", color="tab:purple", lw=1.2)
        self.trail = trail
        ax.set_xlim(-1.2, 1.2)
        ax.set_ylim(*ylim)
        ax.set_zlim(0.0, 2.0)
        ax.set_box_aspect((2.4, ylim[1] - ylim[0], 2.0), zoom=zoom)
        ax.view_init(**_VIEW)
        ax.set_xticks([-1, 0, 1])
        ax.set_yticks(np.arange(np.ceil(ylim[0]), ylim[1] + 1e-9))
        ax.set_zticks([0, 1, 2])
        ax.tick_params(labelsize=6, pad=0)
        for axis in ("x", "y", "z"):
            getattr(ax, f"set_{axis}label")(f"{axis} [m]", fontsize=6, labelpad=-6)

    def show(self, t: float) -> None:
        """Robot and ball at time ``t`` (the robot rests at its last pose after the stroke)."""
        s, dt = self.stroke, self.task.dt
        k = min(round(t / dt), s.joints.shape[0] - 1)
        q = s.joints[k]
        st = self.task.robot.forward_kinematics(q)
        chain = np.stack([q[:3], st.elbow, st.wrist, st.centre])
        self.arm.set_data_3d(*chain.T)
        self.column.set_data_3d([q[0], q[0]], [q[1], q[1]], [0.0, q[2]])
        phi = np.linspace(0, 2 * np.pi, 30)
        R = st.rotation
        rim = st.centre + self.task.robot.racket_radius * (
            np.cos(phi)[:, None] * R[:, 0] + np.sin(phi)[:, None] * R[:, 1]
        )
        self.rim.set_data_3d(*rim.T)
        b = min(round(t / dt), s.ball.shape[0] - 1)
        self.ball.set_data_3d([s.ball[b, 0]], [s.ball[b, 1]], [s.ball[b, 2]])
        if self.trail:  # the base's path so far, on the floor
            base = s.joints[: k + 1, :3]
            self.base_track.set_data_3d(base[:, 0], base[:, 1], np.zeros(k + 1))


def draw_strokes(
    task: TableTennisModel,
    strokes: list[Stroke3D],
    stem: str | os.PathLike,
    instants: tuple[float, ...] = (0.0, 0.5, 0.62, 0.7, 0.8),
    *,
    title: str = "",
) -> list[Path]:
    """Paper Fig. 3: a row per stroke (its label names the sub-policy and the ball), a panel per
    instant (s), the robot's half of the table (the returned ball's landing point is marked if it
    lands there), a key to the markers and ``title`` (the policy shown) on top; writes
    ``stem.png``."""
    cols = len(instants)
    fig = _figure(2.8 * cols, 2.9 * len(strokes) + 0.9)
    fig.suptitle(title or "table tennis strokes", fontsize=10, y=0.995)
    _key(fig, top=0.975)
    for r, stroke in enumerate(strokes):
        for c, t in enumerate(instants):
            ax = fig.add_subplot(len(strokes), cols, r * cols + c + 1, projection="3d")
            panel = _Panel(ax, task, stroke, trail=True, zoom=1.2)
            panel.show(t)
            title = f"t = {t:.2f} s"
            if np.isfinite(stroke.hit_time) and abs(t - stroke.hit_time) < 0.015:
                title += " (hit)"
            ax.set_title(title, fontsize=8, pad=0)
        row_top = 0.92 - r * 0.92 / len(strokes)
        fig.text(0.01, row_top, stroke.label, fontsize=9, weight="bold")
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.9, wspace=0.0, hspace=0.3)
    return [atomic_write_figure(f"{stem}.png", fig, format="png", dpi=110)]


def animate_strokes(
    task: TableTennisModel,
    strokes: list[Stroke3D],
    path: str | os.PathLike,
    *,
    frame_time: float = 0.03,
    dpi: int = 90,
    title: str = "",
) -> Path:
    """A GIF of the strokes side by side (one panel each, titled with its sub-policy, ball and
    landing), ``frame_time`` s of simulation per frame played at real speed, until the last ball
    lands or leaves; ``title`` and a key to the markers on top."""
    from PIL import Image

    fig = _figure(max(3.2 * len(strokes), 6.4), 4.3)
    fig.suptitle(title or "table tennis strokes", fontsize=9, y=0.995)
    _key(fig, top=0.95)
    panels = []
    for c, stroke in enumerate(strokes):
        ax = fig.add_subplot(1, len(strokes), c + 1, projection="3d")
        ax.set_title(stroke.label, fontsize=8)
        panels.append(_Panel(ax, task, stroke, trail=True, zoom=1.3))
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.72, wspace=0.0)
    end = max(float(s.times[-1]) for s in strokes)
    times = np.arange(0.0, end + frame_time, frame_time)
    frames = []
    clock = fig.text(0.5, 0.02, "", ha="center", fontsize=8)
    for t in times:
        for panel in panels:
            panel.show(float(t))
        clock.set_text(f"t = {t:.2f} s")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        buf.seek(0)
        frames.append(Image.open(buf).convert("P", palette=Image.Palette.ADAPTIVE, colors=64))
    out = io.BytesIO()
    frames[0].save(
        out,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=round(1000 * frame_time),
        loop=0,
    )
    path = Path(path)
    atomic_write_bytes(path, out.getvalue())
    return path


def draw_figures(
    task: TableTennisModel,
    policy: GaussianMixturePolicy,
    out: str | os.PathLike,
    rng: np.random.Generator,
    *,
    prefix: str = "",
    animate: bool = True,
    title: str = "",
) -> list[Path]:
    """Write ``<prefix>strokes.png`` (Fig. 3) and, with ``animate``, ``<prefix>strokes.gif`` into
    ``out``; return the paths. ``title`` names the policy shown (e.g. its learner and trial)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig3, anim = select_strokes(task, policy, rng)
    written = draw_strokes(task, fig3, out / f"{prefix}strokes", title=title)
    if animate and anim:
        written.append(animate_strokes(task, anim, out / f"{prefix}strokes.gif", title=title))
    return written


# ---------------------------------------------------------------------------- MuJoCo rendering


def at_time(task: TableTennisModel, stroke: Stroke3D, t: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot's joints (9,) and the ball's centre (3,) of ``stroke`` at time ``t`` (s); the
    robot rests at its last pose after the stroke, the ball at the end of its path."""
    k = max(0, round(t / task.dt))
    q = stroke.joints[min(k, stroke.joints.shape[0] - 1)]
    return q, stroke.ball[min(k, stroke.ball.shape[0] - 1)]


def render_frames(
    task: TableTennisModel,
    joints: np.ndarray,
    balls: np.ndarray,
    *,
    paths: Sequence[np.ndarray | None] | None = None,
    width: int = 640,
    height: int = 480,
    labels: Sequence[str] | None = None,
) -> np.ndarray:
    """MuJoCo frames of the table tennis scene (camera :data:`MUJOCO_VIEW`), shape (F, H, W, 3)
    uint8.

    The targets are drawn as red crosses on the table; the ball's path as an orange line.

    Parameters
    ----------
    task : TableTennis
    joints : array, shape (F, 9)
        The robot's joint positions of each frame.
    balls : array, shape (F, 3)
        The ball's centre of each frame.
    paths : sequence of F arrays of shape (P_f, 3) or None, optional
        A ball path per frame (e.g. the path so far).
    width, height : int
    labels : sequence of str, optional
        A caption per frame.
    """
    joints = check_array(joints, "joints", (None, 9))
    balls = check_array(balls, "balls", (joints.shape[0], 3))
    F = joints.shape[0]
    if paths is not None and len(paths) != F:
        raise ValueError(f"paths must hold {F} paths, got {len(paths)}")
    if labels is not None and len(labels) != F:
        raise ValueError(f"labels must hold {F} captions, got {len(labels)}")
    mujoco = import_mujoco()
    model = mujoco.MjModel.from_xml_string(scene_mjcf(task))
    model.vis.quality.numslices, model.vis.quality.numstacks = 16, 8  # software GL: fewer faces
    # the free camera (camera -1) is placed from the model's statistics and default view
    model.stat.center[:] = MUJOCO_VIEW["lookat"]
    model.stat.extent = float(MUJOCO_VIEW["distance"]) / 1.5  # type: ignore[arg-type]
    model.vis.global_.azimuth = MUJOCO_VIEW["azimuth"]
    model.vis.global_.elevation = MUJOCO_VIEW["elevation"]
    h = task.ball.table_height + 0.003
    cross: list[tuple[np.ndarray, np.ndarray, float, Sequence[float]]] = []
    for tx, ty in task.targets:
        for dx, dy in ((0.05, 0.05), (0.05, -0.05)):
            cross.append(
                (np.array([tx - dx, ty - dy, h]), np.array([tx + dx, ty + dy, h]), 0.008, _RED)
            )
    qpos = np.zeros((F, model.nq))
    qpos[:, :9] = joints
    qpos[:, 9:12] = balls
    qpos[:, 12] = 1.0  # the ball's orientation (unit quaternion)
    frames = []
    with OffscreenRenderer(model, height, width) as renderer:
        for f in range(F):
            extra = list(cross)
            path = None if paths is None else paths[f]
            if path is not None and len(path) > 1:
                every = max(1, len(path) // 60)  # ~60 segments: smooth enough, fast
                line = np.concatenate([path[::every], path[-1:]])
                extra += [(a, b, 0.006, _ORANGE) for a, b in itertools.pairwise(line)]
            frame = renderer.render(qpos[f], capsules=extra)
            frames.append(label_frame(frame, labels[f], _WHITE) if labels is not None else frame)
    return np.stack(frames)


def shown_time(task: TableTennisModel, stroke: Stroke3D) -> float:
    """When a picture shows ``stroke``: at its hit, or at the nominal arrival time if it missed."""
    return stroke.hit_time if np.isfinite(stroke.hit_time) else task.arrival_time


def render_stroke(
    task: TableTennisModel, stroke: Stroke3D, t: float, caption: str, *, width: int, height: int
) -> np.ndarray:
    """One MuJoCo frame (H, W, 3) of ``stroke`` at time ``t`` with the ball's whole path."""
    q, ball = at_time(task, stroke, t)
    return render_frames(
        task, q[None], ball[None], paths=[stroke.ball], width=width, height=height, labels=[caption]
    )[0]


def stroke_caption(task: TableTennisModel, details: Mapping[str, np.ndarray], i: int) -> str:
    """What row ``i`` of :meth:`TableTennis.evaluate_details`'s details did: "lands 0.12 m from target 2",
    "net", "out", "own half" or "miss"."""
    if bool(details["landed"][i]):
        k = int(details["nearest_target"][i])
        return f"lands {float(details['target_distance'][i]):.2f} m from target {k + 1}"
    return OUTCOMES[int(details["outcome"][i])].replace("_", " ")


def best_strokes(
    task: TableTennisModel,
    policy: GaussianMixturePolicy,
    contexts: np.ndarray,
    active: np.ndarray,
    candidates: int,
) -> list[Stroke3D]:
    """Per active sub-policy j, its mean stroke at the best-rewarded of the ``candidates``
    contexts it is most responsible for, captioned with its outcome."""
    k, m = active.size, min(candidates, contexts.shape[0])
    gating = policy.gating_probs(contexts)  # (n, K)
    order = np.argsort(-gating[:, active], axis=0, kind="stable")[:m].T  # (k, m) context indices
    means = policy.means(contexts)  # (n, K, 9)
    ii, jj = order.ravel(), np.repeat(active, m)
    rewards = task.evaluate(contexts[ii], means[ii, jj], jj)
    pick = order[np.arange(k), np.argmax(rewards.reshape(k, m), axis=1)]  # (k,)
    thetas = means[pick, active]
    _, details = task.evaluate_details(contexts[pick], thetas, active)
    names = [task.strokes[s].name for s in task.stroke_of(active)]
    labels = [
        f"sub-policy {j} ({name}): {stroke_caption(task, details, i)}"
        for i, (j, name) in enumerate(zip(active, names, strict=True))
    ]
    return rollouts(task, contexts[pick], thetas, active, labels)


def stroke_frames(
    task: TableTennisModel, stroke: Stroke3D, times: np.ndarray, *, width: int, height: int
) -> np.ndarray:
    """MuJoCo frames (F, H, W, 3) of ``stroke`` at ``times`` (F,), the ball's path so far drawn,
    each captioned with its time first."""
    states = [at_time(task, stroke, float(t)) for t in times]
    return render_frames(
        task,
        np.stack([q for q, _ in states]),
        np.stack([b for _, b in states]),
        paths=[stroke.ball[: round(t / task.dt) + 1] for t in times],
        width=width,
        height=height,
        labels=[f"t = {t:.2f} s  {stroke.label}" for t in times],
    )


def render_subpolicies(
    task: TableTennisModel,
    policy: GaussianMixturePolicy,
    rng: np.random.Generator,
    out_dir: str | os.PathLike,
    *,
    width: int = 640,
    height: int = 480,
    n_contexts: int = 100,
    candidates: int = 8,
    frame_time: float = 0.04,
    duration: float | None = None,
) -> list[Path]:
    """Pictures and a video of the active sub-policies (``ladips render``; see
    :meth:`TableTennis.render_subpolicies`).

    Each active sub-policy j (:meth:`GaussianMixturePolicy.active` over ``n_contexts`` contexts
    from ``rng``) plays its mean at each of the ``candidates`` drawn contexts it is most
    responsible for (largest gating probability); the best-rewarded of those strokes is shown:
    ``subpolicy_{j}.png``, the robot and racket at the hit (at ``arrival_time`` for a miss) with
    the ball's whole path and the outcome in the caption; ``subpolicies.gif``, every sub-policy's
    stroke one after the other, ``frame_time`` s of simulation per frame at real speed, each over
    ``duration`` s (default ``arrival_time + 1.5 return_time``: the return has landed), that is
    ``round(duration / frame_time) + 1`` frames per sub-policy, each captioned with its time first
    (a GIF merges equal consecutive frames; the clock keeps them apart).

    Returns
    -------
    list of Path
        The pictures in sub-policy order, then the GIF (none without an active sub-policy).
    """
    rng = check_rng(rng)
    frame_time = check_positive(frame_time, "frame_time")
    if duration is None:
        duration = task.arrival_time + 1.5 * task.return_time
    duration = check_positive(duration, "duration")
    candidates = check_count(candidates, "candidates")
    out = Path(out_dir)
    contexts = task.sample_contexts(n_contexts, rng)
    active = np.flatnonzero(policy.active(contexts))
    if not active.size:
        return []
    strokes = best_strokes(task, policy, contexts, active, candidates)
    written = []
    for j, stroke in zip(active, strokes, strict=True):
        t = shown_time(task, stroke)
        caption = f"{stroke.label}; t = {t:.2f} s" + (
            " (hit)" if np.isfinite(stroke.hit_time) else ""
        )
        picture = render_stroke(task, stroke, t, caption, width=width, height=height)
        written.append(write_png(out / f"subpolicy_{j}.png", picture))
    times = frame_time * np.arange(round(duration / frame_time) + 1)
    video = [stroke_frames(task, stroke, times, width=width, height=height) for stroke in strokes]
    written.append(write_gif(out / "subpolicies.gif", np.concatenate(video), fps=1.0 / frame_time))
    return written
