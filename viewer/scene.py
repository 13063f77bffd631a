"""What the viewer draws, computed from recorded `Trajectory` files, and the viser scene that
draws it.

`RunData` turns one trajectory into what one frame shows: the base pose and joint angles (the
robot, from the same URDF every engine loads: `RobotParams.urdf()` of the run's recorded
robot), the support polygon (convex hull of the loaded soles' corners), the ZMP and ZMP_d
(``zmp_d_world``, derived from the controller's ``zmp_d``, when it has one), each loaded
sole's ground force as an arrow at that sole's centre of pressure, and for the whole run the
footprints at impacts (the new stance sole's corners on each touchdown tick) and the path
of the feet's midpoints at the start and at each touchdown.

`RobotScene` builds that on a `viser.ViserServer`. Several runs are drawn side by side
(``layout="side"``: run k shifted by k · `SIDE_GAP` along y) or overlaid (``"overlay"``:
the later runs ghosted, see-through). The camera follows the first run's base along x by moving
the world under it (``follow``), so a 20-step walk stays in view, in the live viewer and in
an exported file alike (viser's recordings hold scene messages, not camera moves)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInput
from ..core.robot import JOINT_NAMES, RobotParams
from ..core.trajectory import Trajectory

#: RGB of run k's robot (and its markers): orange, blue, green, purple, then repeated
RUN_COLORS = ((232, 118, 28), (40, 110, 220), (40, 160, 70), (150, 60, 190))
#: lateral distance between runs drawn side by side (m): the hip width is 0.19 m and a
#: walk drifts up to ~0.1 m sideways in 20 steps (README, Fig. 18), so 1 m keeps them apart
SIDE_GAP = 1.0
#: arrow length per newton of ground force: the robot's weight (273 N) is drawn 0.27 m long
FORCE_SCALE = 1e-3
#: a ghosted run's robot opacity
GHOST_ALPHA = 0.45
ZMP_COLOR = (220, 30, 30)
ZMP_D_COLOR = (30, 30, 30)
POLY_COLOR = (20, 150, 140)


def load_run(path: str | Path) -> Trajectory:
    """A trajectory file, or `InvalidInput` (one line) when it is missing, not a stridelab
    trajectory or has no ticks."""
    p = Path(path)
    if not p.exists():
        raise InvalidInput(f"run file not found: {p}")
    if p.is_dir():
        raise InvalidInput(f"run file is a directory: {p}")
    try:
        tr = Trajectory.load(p)
    except InvalidInput:
        raise
    except Exception as e:  # noqa: BLE001 - a zip that numpy cannot read, a bad header...
        raise InvalidInput(
            f"not a stridelab trajectory file: {p}: {type(e).__name__}: {e}"
        ) from None
    if len(tr) == 0:
        raise InvalidInput(f"run file has no ticks: {p}")
    if tr.states.ndim != 2 or tr.states.shape[1] != 41 or tr.sole_corners.shape[1:] != (2, 4, 3):
        raise InvalidInput(f"not a stridelab trajectory file: {p}: unexpected array shapes")
    if not np.all(np.isfinite(tr.states[:, :21])):
        # a diverged run's last rows may be non-finite: keep the finite head
        ok = np.all(np.isfinite(tr.states[:, :21]), axis=1)
        n = int(np.argmin(ok)) if not ok.all() else len(ok)
        if n == 0:
            raise InvalidInput(f"run file has no finite state: {p}")
        tr = _head(tr, n)
    return tr


def _head(tr: Trajectory, n: int) -> Trajectory:
    return tr.take(slice(0, n))


def robot_of(tr: Trajectory) -> RobotParams:
    """The plant's robot as the run recorded it (the defaults for a run that did not)."""
    d = tr.meta.get("robot")
    return RobotParams.from_dict(d) if isinstance(d, dict) else RobotParams()


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of 2D points, monotone chain."""
    pts = sorted(map(tuple, np.round(points, 12)))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


@dataclass
class Frame:
    """What one instant of one run shows (world coordinates, before any layout offset)."""

    base_pos: np.ndarray  # (3,)
    base_wxyz: np.ndarray  # (4,)
    q: np.ndarray  # (14,) canonical order
    polygon: np.ndarray  # (k, 3) closed loop of the support polygon (k = 0: none loaded)
    zmp: np.ndarray | None  # (3,)
    zmp_d: np.ndarray | None  # (3,)
    forces: np.ndarray  # (m, 2, 3) arrows, from the CoP to CoP + F · FORCE_SCALE


class RunData:
    """One trajectory, read for drawing."""

    def __init__(self, tr: Trajectory, name: str = "") -> None:
        self.tr = tr
        self.name = name
        self.robot = robot_of(tr)
        self.time = np.asarray(tr.time, float)
        m = tr.meta
        steps = sum(e.get("kind") == "touchdown" for e in tr.events)
        reason = m.get("reason")
        end = (
            f"{steps} steps"
            if reason in (None, "steps", "duration", "done")
            else f"{reason} at {float(self.time[-1]):.2f} s"
        )
        self.label = (
            " · ".join(str(x) for x in (m.get("backend"), m.get("controller"), end) if x) or name
        )
        self.footprints = self._footprints()
        self.midpoints = self._midpoints()

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def index(self, t: float) -> int:
        """The last tick at or before ``t`` (s from the run's start), clipped to the run."""
        i = int(np.searchsorted(self.time, self.time[0] + t, side="right")) - 1
        return min(max(i, 0), len(self.time) - 1)

    def _touchdown_ticks(self) -> list[tuple[int, int]]:
        out = []
        for e in self.tr.events:
            if e.get("kind") == "touchdown" and "time" in e:
                i = self.index(float(e["time"]) - self.time[0])
                side = 0 if e.get("new_stance", "right") == "right" else 1
                out.append((i, side))
        return out

    def _footprints(self) -> np.ndarray:
        """(n, 4, 3): the new stance sole's corners P1..P4 at each touchdown, and the first
        stance sole at the start."""
        prints = [self.tr.sole_corners[0, int(self.tr.stance[0])]]
        prints += [self.tr.sole_corners[i, side] for i, side in self._touchdown_ticks()]
        return np.array(prints)

    def _midpoints(self) -> np.ndarray:
        """(n, 3): the feet's midpoint (mean of the two sole centres) at the start and at each
        touchdown (as `core.heading` defines it)."""
        ticks = [0] + [i for i, _ in self._touchdown_ticks()]
        centres = self.tr.sole_corners[ticks].mean(axis=2)  # (n, 2, 3)
        return centres.mean(axis=1)

    def frame(self, i: int) -> Frame:
        tr = self.tr
        s = tr.states[i]
        pos = s[0:3]
        x, y, z, w = s[3:7]
        q = s[7:21]
        loaded = [k for k in range(2) if tr.in_contact[i, k] and tr.wrenches[i, k, 2] > 1e-6]
        if loaded:
            pts = np.concatenate([tr.sole_corners[i, k] for k in loaded])
            hull = _hull(pts[:, :2])
            zc = float(pts[:, 2].mean()) + 1e-3  # 1 mm above the soles, not hidden in them
            polygon = np.column_stack([hull, np.full(len(hull), zc)])
        else:
            polygon = np.zeros((0, 3))
        zmp = tr.zmp[i] if np.all(np.isfinite(tr.zmp[i])) else None
        zd = tr.extras.get("zmp_d_world")
        zmp_d = None
        if zd is not None and zd.shape[1:] == (3,) and np.all(np.isfinite(zd[i])):
            zmp_d = zd[i]
        arrows = []
        for k in loaded:
            f = tr.wrenches[i, k, :3]
            mom = tr.wrenches[i, k, 3:]
            c = tr.sole_corners[i, k].mean(axis=0)
            cop = c + np.array([-mom[1] / f[2], mom[0] / f[2], 0.0])  # on the sole plane
            arrows.append([cop, cop + f * FORCE_SCALE])
        return Frame(
            pos.copy(),
            np.array([w, x, y, z]),
            q.copy(),
            polygon,
            zmp,
            zmp_d,
            np.array(arrows).reshape(-1, 2, 3),
        )


def _segments_of_loop(loop: np.ndarray) -> np.ndarray:
    return np.stack([loop, np.roll(loop, -1, axis=0)], axis=1)


class RobotScene:
    """The runs drawn on a viser server; `show(t)` puts every run at time ``t``."""

    def __init__(
        self,
        server,
        runs: list[RunData],
        layout: str = "side",
        follow: bool = True,
        camera: bool = True,
    ) -> None:
        from viser.extras import ViserUrdf

        if layout not in ("side", "overlay"):
            raise InvalidInput(f"unknown layout {layout!r}; valid: side, overlay")
        self.server = server
        self.runs = runs
        self.layout = layout
        self.follow = follow
        sc = server.scene
        sc.set_up_direction("+z")
        # no shadows: a plain scene that software WebGL (headless browsers) draws fast
        sc.add_light_hemisphere("/light_sky", intensity=0.7)
        sc.add_light_directional(
            "/light_sun", intensity=1.2, cast_shadow=False, position=(3.0, 4.0, 6.0)
        )
        self.world = sc.add_frame("/world", show_axes=False)
        x0, x1 = self._x_range()
        length = max(10.0, x1 - x0 + 10.0)
        width = 8.0 + SIDE_GAP * (len(runs) - 1 if layout == "side" else 0)
        sc.add_grid(
            "/world/ground",
            width=length,
            height=width,
            cell_size=0.1,
            section_size=1.0,
            plane_color=(235, 235, 228),
            plane_opacity=1.0,
            position=((x0 + x1) / 2, self._offset(len(runs) - 1)[1] / 2, 0.0),
        )
        self._robots = []
        self._bases = []
        for k, run in enumerate(runs):
            rgb = RUN_COLORS[k % len(RUN_COLORS)]
            off = self._offset(k)
            root = f"/world/run{k}"
            sc.add_frame(root, show_axes=False, position=off)
            base = sc.add_frame(f"{root}/base", show_axes=False)
            ghost = layout == "overlay" and k > 0
            color = tuple(c / 255 for c in rgb) + ((GHOST_ALPHA,) if ghost else ())
            robot = ViserUrdf(
                server,
                _urdf_file(run.robot),
                root_node_name=f"{root}/base/robot",
                mesh_color_override=color,
            )
            names = robot.get_actuated_joint_names()
            missing = sorted(set(JOINT_NAMES) - set(names))
            if missing:
                raise InvalidInput(f"the run's URDF lacks joints {', '.join(missing)}")
            self._robots.append((robot, [JOINT_NAMES.index(n) for n in names]))
            self._bases.append(base)
            if len(run.footprints):
                segs = np.concatenate(
                    [_segments_of_loop(fp + [0, 0, 5e-4]) for fp in run.footprints]
                )
                sc.add_line_segments(f"{root}/footprints", segs, rgb, thickness=0.01)
            if len(run.midpoints) > 1:
                sc.add_spline_catmull_rom(
                    f"{root}/midpoints", run.midpoints + [0, 0, 1e-3], color=rgb, thickness=0.006
                )
                sc.add_point_cloud(
                    f"{root}/midpoint_dots",
                    run.midpoints + [0, 0, 1e-3],
                    colors=rgb,
                    point_size=0.025,
                    point_shape="circle",
                )
            sc.add_label(f"{root}/base/label", run.label, position=(0.0, 0.0, 0.45 + 0.1 * k))
        self.show(0.0)
        if camera:  # (an export sets it once its recording has started)
            self.set_camera()

    def _x_range(self) -> tuple[float, float]:
        xs = np.concatenate([r.tr.states[:, 0] for r in self.runs])
        return float(xs.min()), float(xs.max())

    def _offset(self, k: int) -> tuple[float, float, float]:
        return (0.0, -SIDE_GAP * k, 0.0) if self.layout == "side" else (0.0, 0.0, 0.0)

    def set_camera(self) -> None:
        """Look at the first robot from its left front, the whole layout in view (the initial
        camera of every client, and of a recording made after this call)."""
        mid_y = self._offset(len(self.runs) - 1)[1] / 2
        f0 = self.runs[0].frame(0)
        x = 0.0 if self.follow else float(f0.base_pos[0])
        target = np.array([x, f0.base_pos[1] + mid_y, 0.5])
        cam = self.server.initial_camera
        side = self.layout == "side" and len(self.runs) > 1
        span = 1.0 + 0.5 * SIDE_GAP * (len(self.runs) - 1 if side else 0)
        # one run: from its left front; side by side: more from the front, so that runs
        # placed along −y appear next to each other, not behind one another
        view = np.array([2.6, 1.3, 0.45]) if side else np.array([1.3, 2.6, 0.45])
        cam.position = tuple(target + view * span)
        cam.look_at = tuple(target)
        cam.up = (0.0, 0.0, 1.0)
        cam.fov = np.deg2rad(50.0)

    @property
    def duration(self) -> float:
        return max(r.duration for r in self.runs)

    def show(self, t: float) -> None:
        """Every run at ``t`` s from its start (a shorter run stays at its last tick)."""
        sc = self.server.scene
        with self.server.atomic():
            for k, run in enumerate(self.runs):
                f = run.frame(run.index(t))
                if k == 0 and self.follow:
                    self.world.position = (-float(f.base_pos[0]), 0.0, 0.0)
                base = self._bases[k]
                base.position = f.base_pos
                base.wxyz = f.base_wxyz
                robot, order = self._robots[k]
                robot.update_cfg(f.q[order])
                rgb = RUN_COLORS[k % len(RUN_COLORS)]
                root = f"/world/run{k}"
                if len(f.polygon) >= 2:
                    sc.add_line_segments(
                        f"{root}/support", _segments_of_loop(f.polygon), POLY_COLOR, thickness=0.008
                    )
                else:
                    sc.add_line_segments(
                        f"{root}/support",
                        np.zeros((1, 2, 3)),
                        POLY_COLOR,
                        thickness=0.0,
                        visible=False,
                    )
                for name, p, col in (("zmp", f.zmp, ZMP_COLOR), ("zmp_d", f.zmp_d, ZMP_D_COLOR)):
                    visible = p is not None
                    pos = (p + [0, 0, 2e-3]) if visible else np.zeros(3)
                    sc.add_icosphere(
                        f"{root}/{name}",
                        radius=0.02 if name == "zmp" else 0.013,
                        color=col,
                        position=pos,
                        visible=visible,
                    )
                if len(f.forces):
                    sc.add_arrows(
                        f"{root}/forces",
                        f.forces,
                        rgb,
                        shaft_radius=0.008,
                        head_radius=0.02,
                        head_length=0.04,
                    )
                else:
                    sc.add_arrows(
                        f"{root}/forces", np.zeros((1, 2, 3)) + [0, 0, -1], rgb, visible=False
                    )


_URDF_CACHE: dict[str, Path] = {}


def _urdf_file(robot: RobotParams) -> Path:
    """The robot's URDF written once per robot to a temporary file (yourdfpy loads paths)."""
    import hashlib
    import tempfile

    text = robot.urdf()
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    p = _URDF_CACHE.get(key)
    if p is None or not p.exists():
        p = Path(tempfile.gettempdir()) / f"stridelab_robot_{key}.urdf"
        p.write_text(text)
        _URDF_CACHE[key] = p
    return p
