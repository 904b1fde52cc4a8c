"""Random peg-in-hole layouts: one board per integer seed (the ``peg-random`` task).

:func:`generate` draws, from ``numpy.random.default_rng(seed)``, a start, a hole and 1-4
axis-aligned walls placed between them, with the numbers of the shipped layouts (start-hole
distance 0.18-0.32 m, wall lengths 0.09-0.52 m, thickness 30-35 mm, height 18 mm at z 0.025 m, all
inside |x|, |y| <= 0.3 m; the 4 m board, 33 mm hole and 30 mm peg of :class:`PegConfig`). A draw
is rejected, and the next one drawn from the same generator, unless

* it passes :meth:`Layout.validate` (start and hole on the board and clear of the walls),
* a grid planner finds a path for the peg's footprint from the start to the hole
  (:func:`plan_path`: BFS on a 5 mm occupancy grid over |x|, |y| <= 0.45 m, the walls grown by the
  peg's half width plus a 5 mm clearance; the peg never rotates, so growing a wall by the square
  footprint is its exact configuration-space obstacle), and
* the straight line from the start to the hole is blocked: it crosses a wall grown by the peg's
  half width (:func:`line_blocked`), so a straight push would hit a wall.

So the same seed gives the same board, and a generated board is the same kind of data as the
shipped files (:class:`Layout`; ``layout.save(path)`` writes a file ``--layout`` loads)::

    >>> gen = generate(7)
    >>> gen.layout.save("peg-random-7.yaml", comment=layout_comment(gen))
    >>> gen.attempts, gen.path.shape        # draws until accepted, the planner's way points

Everything here is plain numpy/scipy (no simulator). The name ``peg-random-<seed>`` is a layout
name like ``peg-t``: ``load_layout("peg-random-7")`` and ``make_task("peg-t", layout="peg-random-7")``
build board 7.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from online_gpis.config import ConfigError, check
from online_gpis.tasks.peg.layout import (
    DEFAULT_BOARD_SIZE_M,
    DEFAULT_HOLE_WIDTH_M,
    DEFAULT_PEG_WIDTH_M,
    Box,
    Layout,
    _polygons_overlap,
)

#: generator id written into the files; bump it when a change would draw other boards
GENERATOR = "peg-random/1"
#: the task id of the generated boards
TASK_ID = "peg-random"
#: rejection reasons, in the order they are checked
REASONS = ("workspace", "invalid", "overlap", "line_clear", "no_path")


@dataclass(frozen=True)
class RandomLayoutConfig:
    """The generator's numbers (m); the defaults are the ranges of the shipped layouts.

    Attributes:
        workspace_half_m: start, hole and walls lie inside |x|, |y| <= this.
        edge_margin_m: start and hole keep this far inside the workspace edge.
        distance_m: (lo, hi) start-hole distance (shipped: 0.20-0.25).
        n_walls: (lo, hi) number of walls, inclusive.
        wall_length_m: (lo, hi) wall length (shipped: 0.09-0.52).
        pocket_length_max_m: longest wall placed beside the hole (shipped cups and stems: <= 0.18).
        wall_thickness_m: (lo, hi) wall thickness (shipped: 0.03-0.035).
        pocket_gap_m: (lo, hi) hole centre to the near face of a wall beside it (shipped 0.015-0.03).
        wall_height_m, wall_z_m: wall height and centre height (shipped: 0.018, 0.025).
        board_size_m, hole_width_m, peg_width_m: PegConfig's board, hole and peg.
        clearance_m: the planner's margin beyond the peg's footprint.
        plan_half_m: the planner's grid covers |x|, |y| <= this.
        resolution_m: the planner's grid step.
        max_attempts: draws before :func:`generate` gives up.
    """

    workspace_half_m: float = 0.3
    edge_margin_m: float = 0.05
    distance_m: tuple[float, float] = (0.18, 0.32)
    n_walls: tuple[int, int] = (1, 4)
    wall_length_m: tuple[float, float] = (0.09, 0.52)
    pocket_length_max_m: float = 0.25
    wall_thickness_m: tuple[float, float] = (0.03, 0.035)
    pocket_gap_m: tuple[float, float] = (0.02, 0.05)
    wall_height_m: float = 0.018
    wall_z_m: float = 0.025
    board_size_m: float = DEFAULT_BOARD_SIZE_M
    hole_width_m: float = DEFAULT_HOLE_WIDTH_M
    peg_width_m: float = DEFAULT_PEG_WIDTH_M
    clearance_m: float = 0.005
    plan_half_m: float = 0.45
    resolution_m: float = 0.005
    max_attempts: int = 1000

    def __post_init__(self) -> None:
        for name in ("distance_m", "n_walls", "wall_length_m", "wall_thickness_m", "pocket_gap_m"):
            lo, hi = getattr(self, name)
            check(0 < lo <= hi, f"{name} must be (lo, hi) with 0 < lo <= hi, got {(lo, hi)}")
        check(self.n_walls[0] >= 1, f"n_walls must start at 1 or more, got {self.n_walls}")
        check(self.resolution_m > 0, f"resolution_m must be positive, got {self.resolution_m}")
        check(self.clearance_m >= 0, f"clearance_m must be >= 0, got {self.clearance_m}")
        check(self.max_attempts >= 1, f"max_attempts must be >= 1, got {self.max_attempts}")
        check(
            self.workspace_half_m < self.plan_half_m < self.board_size_m / 2,
            "need workspace_half_m < plan_half_m < board_size_m / 2",
        )

    @property
    def peg_half_m(self) -> float:
        return self.peg_width_m / 2


DEFAULT_CONFIG = RandomLayoutConfig()


# ----------------------------------------------------------------------------- geometry
def inflated_polygon(box: Box, half_m: float) -> np.ndarray:
    """The footprint of ``box`` grown by an axis-aligned square of half side ``half_m``: (k, 2)
    counter-clockwise. For a peg that never rotates this is its configuration-space obstacle."""
    corners = box.corners_xy()
    if half_m <= 0:
        return corners
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float) * half_m
    pts = (corners[:, None, :] + square[None, :, :]).reshape(-1, 2)
    return _convex_hull(pts)


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the hull (k, 2) counter-clockwise, collinear points dropped."""
    p = sorted({(round(float(x), 12), round(float(y), 12)) for x, y in pts})

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for q in seq:
            while len(out) >= 2 and (
                (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])
            ) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _inside(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Which of ``points`` (N, 2) lie strictly inside the convex ccw polygon (k, 2): (N,) bool."""
    inside = np.ones(points.shape[0], dtype=bool)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        inside &= e[0] * (points[:, 1] - a[1]) - e[1] * (points[:, 0] - a[0]) > 1e-12
    return inside


def _segment_enters(a: np.ndarray, b: np.ndarray, poly: np.ndarray) -> bool:
    """Whether the segment a-b passes through the interior of the convex ccw polygon (clipping)."""
    t_lo, t_hi = 0.0, 1.0
    d = b - a
    for v, w in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = w - v
        n = np.array([e[1], -e[0]])  # outward normal of a ccw edge
        num, den = float(n @ (a - v)), float(n @ d)
        if abs(den) < 1e-15:
            if num >= 0:
                return False
        elif den < 0:
            t_lo = max(t_lo, -num / den)
        else:
            t_hi = min(t_hi, -num / den)
        if t_lo >= t_hi - 1e-12:
            return False
    return True


def blocking_walls(layout: Layout, inflate_m: float = DEFAULT_PEG_WIDTH_M / 2) -> list[str]:
    """Names (or ``boxes[i]``) of the walls that the straight line start -> hole crosses, each
    grown by ``inflate_m`` (default: the peg's half width, so a straight push would hit them)."""
    a, b = np.asarray(layout.start, float), np.asarray(layout.hole, float)
    return [
        box.name or f"boxes[{i}]"
        for i, box in enumerate(layout.boxes)
        if _segment_enters(a, b, inflated_polygon(box, inflate_m))
    ]


def line_blocked(layout: Layout, inflate_m: float = DEFAULT_PEG_WIDTH_M / 2) -> bool:
    """Whether the straight line from the start to the hole crosses a wall grown by ``inflate_m``."""
    return bool(blocking_walls(layout, inflate_m))


def occupancy_grid(
    layout: Layout,
    inflate_m: float,
    half_m: float = DEFAULT_CONFIG.plan_half_m,
    resolution_m: float = DEFAULT_CONFIG.resolution_m,
    board_size_m: float = DEFAULT_BOARD_SIZE_M,
) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy of the peg centre's positions on a square grid.

    Args:
        layout: the walls.
        inflate_m: the walls grow by this (an axis-aligned square of this half side).
        half_m: the grid covers |x|, |y| <= half_m.
        resolution_m: grid step.
        board_size_m: cells where the grown peg leaves the board are occupied too.

    Returns:
        ``occ`` (n, n) bool, ``occ[j, i]`` for the point (xs[i], xs[j]), and ``xs`` (n,), m.
    """
    n_half = int(round(half_m / resolution_m))
    xs = np.arange(-n_half, n_half + 1) * resolution_m
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    occ = np.zeros(pts.shape[0], dtype=bool)
    for box in layout.boxes:
        poly = inflated_polygon(box, inflate_m)
        lo, hi = poly.min(0), poly.max(0)
        near = np.all((pts > lo) & (pts < hi), axis=1)
        occ[near] |= _inside(pts[near], poly)
    occ |= np.abs(pts).max(axis=1) + inflate_m >= board_size_m / 2
    return occ.reshape(xs.size, xs.size), xs


def plan_path(
    layout: Layout,
    inflate_m: float | None = None,
    half_m: float = DEFAULT_CONFIG.plan_half_m,
    resolution_m: float = DEFAULT_CONFIG.resolution_m,
    board_size_m: float = DEFAULT_BOARD_SIZE_M,
) -> np.ndarray | None:
    """Breadth-first search for the peg's centre from the start to the hole on an occupancy grid.

    Args:
        layout: start, hole and walls.
        inflate_m: the walls grow by this; default the peg's half width plus the default clearance.
        half_m, resolution_m, board_size_m: see :func:`occupancy_grid`.

    Returns:
        (P, 2) way points (m) from the start to the hole (4-connected grid moves; the first and
        last are the exact start and hole), or ``None`` when the hole cannot be reached (or the
        start or hole lies off the grid or inside a grown wall).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    if inflate_m is None:
        inflate_m = DEFAULT_CONFIG.peg_half_m + DEFAULT_CONFIG.clearance_m
    occ, xs = occupancy_grid(layout, inflate_m, half_m, resolution_m, board_size_m)
    n = xs.size

    def cell(p: tuple[float, float]) -> int | None:
        i, j = (int(round((v - xs[0]) / resolution_m)) for v in p)
        if not (0 <= i < n and 0 <= j < n) or occ[j, i]:
            return None
        return j * n + i

    s, g = cell(layout.start), cell(layout.hole)
    if s is None or g is None:
        return None
    free = ~occ
    idx = np.arange(n * n).reshape(n, n)
    h = free[:, :-1] & free[:, 1:]
    v = free[:-1, :] & free[1:, :]
    rows = np.concatenate([idx[:, :-1][h], idx[:-1, :][v]])
    cols = np.concatenate([idx[:, 1:][h], idx[1:, :][v]])
    graph = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n * n, n * n))
    _, pred = breadth_first_order(graph.tocsr(), s, directed=False, return_predecessors=True)
    if g != s and pred[g] < 0:
        return None
    chain = [g]
    while chain[-1] != s:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    cells = np.array(chain if len(chain) > 1 else chain * 2)
    path = np.stack([xs[cells % n], xs[cells // n]], axis=1)
    path[0], path[-1] = layout.start, layout.hole
    return path


def path_length(path: np.ndarray) -> float:
    """Length (m) of a polyline (P, 2)."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


# ----------------------------------------------------------------------------- the generator
@dataclass(frozen=True)
class Generated:
    """One accepted board and how it was found.

    Attributes:
        layout: the board (name ``peg-random-<seed>``).
        seed: the generator seed.
        attempts: draws until this one was accepted (1: the first).
        rejections: rejected draws by reason (:data:`REASONS`).
        path: (P, 2) the planner's way points from the start to the hole, m.
        blocking: the walls the straight line crosses.
    """

    layout: Layout
    seed: int
    attempts: int
    rejections: dict[str, int] = field(default_factory=dict)
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    blocking: tuple[str, ...] = ()


def _mm(x: float) -> float:
    return round(float(x), 3) + 0.0  # 1 mm steps, like the shipped files; + 0.0 turns -0.0 to 0.0


def _wall(name: str, centre: np.ndarray, long_y: bool, length: float, thick: float,
          cfg: RandomLayoutConfig) -> Box:
    sx, sy = (thick, length) if long_y else (length, thick)
    sx, sy = _mm(sx), _mm(sy)
    w = cfg.workspace_half_m

    def inside(c: float, size: float) -> float:  # the whole wall inside the workspace, on mm
        lim = math.floor(round((w - size / 2) * 1000, 6)) / 1000
        return _mm(min(max(_mm(c), -lim), lim))

    centre_xyz = (inside(centre[0], sx), inside(centre[1], sy), cfg.wall_z_m)
    return Box(centre=centre_xyz, size=(sx, sy, cfg.wall_height_m), name=name)


def _draw(rng: np.random.Generator, cfg: RandomLayoutConfig, name: str, n: int) -> Layout | None:
    """One candidate board with ``n`` walls (``None``: the hole fell outside the workspace)."""
    inner = cfg.workspace_half_m - cfg.edge_margin_m
    start = rng.uniform(-inner, inner, size=2)
    dist = rng.uniform(*cfg.distance_m)
    angle = rng.uniform(-math.pi, math.pi)
    seg = dist * np.array([math.cos(angle), math.sin(angle)])
    hole = start + seg
    if np.abs(hole).max() > inner:
        return None
    start, hole = np.array([_mm(v) for v in start]), np.array([_mm(v) for v in hole])
    seg = hole - start
    along = seg / np.linalg.norm(seg)
    perp = np.array([-along[1], along[0]])
    across = abs(along[0]) >= abs(along[1])  # a wall across the line runs along y
    boxes: list[Box] = []
    for i in range(n):
        kind = "blocker" if i == 0 else str(rng.choice(["blocker", "pocket", "wall"], p=[0.4, 0.4, 0.2]))
        thick = rng.uniform(*cfg.wall_thickness_m)
        if kind == "blocker":  # across the line between start and hole
            length = rng.uniform(*cfg.wall_length_m)
            centre = start + rng.uniform(0.3, 0.7) * seg + rng.uniform(-0.06, 0.06) * perp
            long_y = across if rng.random() < 0.85 else not across
        elif kind == "pocket":  # beside the hole, as the shipped cups and pockets
            length = rng.uniform(cfg.wall_length_m[0], cfg.pocket_length_max_m)
            side = int(rng.integers(4))  # -x, +x, -y, +y of the hole
            gap = rng.uniform(*cfg.pocket_gap_m) + thick / 2
            shift = rng.uniform(-0.4, 0.4) * length
            long_y = side < 2
            normal = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]][side], dtype=float)
            centre = hole + gap * normal + shift * np.array([normal[1], normal[0]])
        else:  # anywhere near the start-hole line
            length = rng.uniform(*cfg.wall_length_m)
            centre = start + rng.uniform(-0.2, 1.2) * seg + rng.uniform(-0.15, 0.15) * perp
            long_y = bool(rng.random() < 0.5)
        boxes.append(_wall(f"{kind} {i + 1}", centre, long_y, length, thick, cfg))
    return Layout(name=name, hole=(float(hole[0]), float(hole[1])),
                  start=(float(start[0]), float(start[1])), boxes=tuple(boxes))


def _long_axis(box: Box) -> float:
    return (box.yaw + (0.0 if box.size[0] >= box.size[1] else math.pi / 2)) % math.pi


def stacked_walls(layout: Layout) -> list[tuple[str, str]]:
    """Pairs of parallel walls that overlap (one thick wall drawn twice). Crossing walls may
    overlap, as the shipped T's stem and bar and the U's arms and bottom bar do."""
    pairs = []
    boxes = layout.boxes
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            d = abs(_long_axis(a) - _long_axis(b))
            if min(d, math.pi - d) < 1e-6 and _polygons_overlap(a.corners_xy(), b.corners_xy()):
                pairs.append((a.name, b.name))
    return pairs


def check_layout(layout: Layout, cfg: RandomLayoutConfig = DEFAULT_CONFIG) -> tuple[str | None, Any]:
    """The generator's acceptance test of one board.

    Returns:
        ``(None, (path, blocking))`` when accepted, else ``(reason, None)`` with the first failing
        rule of :data:`REASONS` (``invalid``: :meth:`Layout.validate` refused it; ``overlap``:
        :func:`stacked_walls`).
    """
    try:
        layout.validate(cfg.board_size_m, cfg.hole_width_m, cfg.peg_width_m)
    except ConfigError:
        return "invalid", None
    if stacked_walls(layout):
        return "overlap", None
    blocking = blocking_walls(layout, cfg.peg_half_m)
    if not blocking:
        return "line_clear", None
    path = plan_path(layout, cfg.peg_half_m + cfg.clearance_m, cfg.plan_half_m, cfg.resolution_m,
                     cfg.board_size_m)
    if path is None:
        return "no_path", None
    return None, (path, tuple(blocking))


def generate(seed: int, config: RandomLayoutConfig | None = None) -> Generated:
    """The board of ``seed``: the number of walls (uniform in ``n_walls``) first, then boards with
    that many walls drawn from ``default_rng(seed)`` until one passes :func:`check_layout`.

    Raises:
        ConfigError: a negative seed, or no board accepted within ``max_attempts`` draws.
    """
    cfg = DEFAULT_CONFIG if config is None else config
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"layout seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    n_walls = int(rng.integers(cfg.n_walls[0], cfg.n_walls[1] + 1))  # fixed per seed: uniform
    rejections: Counter[str] = Counter()
    for attempt in range(1, cfg.max_attempts + 1):
        layout = _draw(rng, cfg, layout_name(seed), n_walls)
        if layout is None:
            rejections["workspace"] += 1
            continue
        reason, found = check_layout(layout, cfg)
        if reason is not None:
            rejections[reason] += 1
            continue
        path, blocking = found
        return Generated(layout, int(seed), attempt, {r: rejections[r] for r in REASONS}, path, blocking)
    raise ConfigError(f"no random layout accepted for seed {seed} in {cfg.max_attempts} draws")


def layout_name(seed: int) -> str:
    """The name of the board of ``seed``: ``peg-random-<seed>`` (``load_layout`` takes it)."""
    return f"{TASK_ID}-{int(seed)}"


def seed_from_name(name: str) -> int | None:
    """The seed of a generated board's name ``peg-random-<seed>``, else ``None``."""
    m = re.fullmatch(rf"{TASK_ID}-(\d+)", str(name).strip())
    return int(m.group(1)) if m else None


def random_layout(seed: int, config: RandomLayoutConfig | None = None) -> Layout:
    """The :class:`Layout` of ``seed`` (see :func:`generate`)."""
    return generate(seed, config).layout


def layout_comment(gen: Generated) -> str:
    """Header lines for a generated board's file: generator, seed, how to regenerate it."""
    straight = float(np.linalg.norm(np.subtract(gen.layout.hole, gen.layout.start)))
    return (
        f"{gen.layout.name}: generated board, seed {gen.seed} ({GENERATOR}, "
        "online_gpis.tasks.peg.random_layout)\n"
        f"regenerate: python scripts/make_random_layouts.py --seeds {gen.seed} --out DIR "
        f"(or load_layout({gen.layout.name!r}))\n"
        f"accepted at draw {gen.attempts}; planner path {path_length(gen.path):.3f} m "
        f"(straight line {straight:.3f} m, blocked by {', '.join(gen.blocking)})\n"
        "Boxes: centre [x, y, z] (m), size [sx, sy, sz] full extents (m), yaw (rad)."
    )


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"``, ``"0,4,7-9"`` -> the seeds, in order, without repeats."""
    seeds: list[int] = []
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            rng = range(int(lo), int(hi) + 1) if sep else range(int(lo), int(lo) + 1)
        except ValueError:
            raise ConfigError(f"seeds: {part!r} is not N or N-M") from None
        if rng.start < 0 or len(rng) == 0:
            raise ConfigError(f"seeds: {part!r} is not a non-negative N or N-M with N <= M")
        seeds += [s for s in rng if s not in seeds]
    if not seeds:
        raise ConfigError(f"seeds: no seed in {text!r}")
    return seeds


def write_layouts(seeds: list[int], out_dir: str | Path,
                  config: RandomLayoutConfig | None = None) -> list[tuple[Path, Generated]]:
    """Generate the boards of ``seeds`` and write each as ``out_dir/peg-random-<seed>.yaml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for s in seeds:
        gen = generate(s, config)
        written.append((gen.layout.save(out / f"{gen.layout.name}.yaml", layout_comment(gen)), gen))
    return written


def acceptance(gens: list[Generated]) -> dict[str, Any]:
    """Draws, acceptances and rejections by reason over ``gens``."""
    draws = sum(g.attempts for g in gens)
    rejected = {r: sum(g.rejections.get(r, 0) for g in gens) for r in REASONS}
    return {"boards": len(gens), "draws": draws, "rate": len(gens) / draws if draws else math.nan,
            "rejected": rejected}


def draw_layouts(gens: list[Generated], path: str | Path, cols: int = 4,
                 config: RandomLayoutConfig | None = None) -> Path:
    """A grid of boards: walls (grey), the walls grown by the peg footprint + clearance (dashed),
    start (green peg footprint), hole (black), straight line (red), planner path (blue)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    cfg = DEFAULT_CONFIG if config is None else config
    rows = max(1, math.ceil(len(gens) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.7 * rows), squeeze=False)
    lim = cfg.workspace_half_m + 0.05
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, gen in zip(axes.ravel(), gens, strict=False):
        lay = gen.layout
        ax.set_axis_on()
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
        ws = cfg.workspace_half_m
        ax.add_patch(Rectangle((-ws, -ws), 2 * ws, 2 * ws, fill=False, ec="#cccccc", lw=0.6))
        for box in lay.boxes:
            grown = inflated_polygon(box, cfg.peg_half_m + cfg.clearance_m)
            ax.add_patch(Polygon(grown, closed=True, fill=False, ec="#999999", lw=0.6, ls="--"))
            ax.add_patch(Polygon(box.corners_xy(), closed=True, fc="#555555", ec="none"))
        p = cfg.peg_width_m
        ax.add_patch(Rectangle((lay.start[0] - p / 2, lay.start[1] - p / 2), p, p, fc="#2ca02c"))
        h = cfg.hole_width_m
        ax.add_patch(Rectangle((lay.hole[0] - h / 2, lay.hole[1] - h / 2), h, h, fc="black"))
        ax.plot(*np.array([lay.start, lay.hole]).T, color="#d62728", lw=0.8, ls=":")
        if gen.path.size:
            ax.plot(gen.path[:, 0], gen.path[:, 1], color="#1f77b4", lw=1.0)
        ax.set_title(f"seed {gen.seed}: {len(lay.boxes)} wall(s), draw {gen.attempts}", fontsize=7)
    stats = acceptance(gens)
    fig.suptitle(
        f"{TASK_ID} boards ({GENERATOR}); accepted {stats['boards']} of {stats['draws']} draws",
        fontsize=9,
    )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
