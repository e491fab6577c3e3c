"""Generate a wad of worm-like fibres between lateral walls (paper, section 2).

Each fibre starts at a random point on one of the four lateral walls (x, y = 0 or L) with
a direction uniform over the inward hemisphere and grows as a discrete worm-like chain of
step l_s whose bending angles follow :mod:`wadsim.fibres.wlc`, so ⟨cos θ(s)⟩ =
exp(−s/L_p). Beads of diameter d are placed on the centreline at exactly the bond length b
from each other. A fibre ends when it reaches a lateral wall (its centreline is cut at the
plane where a bead touches the wall), at ``max_fibre_length``, or when the total length is
reached (the last fibre is cut to hit it). Bead centres stay at least d/2 from every wall.

The top and bottom planes (z = 0, H) and the other fibres confine the walk, and the walk
is *restricted*, not reflected: a step whose end would leave the slab, or whose beads
would come closer than d to a bead of another fibre (or of the same fibre more than
``self_exclusion_length`` away along the contour), is redrawn from the same bending law.
So every accepted bend is one the chain's own law draws; a reflection would instead fold
the tangent back by up to 180° at the plane, a hairpin the law makes with probability
~e^{-2κ}. When ``max_attempts`` redraws fail (a fibre heading steeply into a plane, or
into a crowd), the walk backtracks 2, 4, 8, ... steps and grows again from there, and if
it would have to go back to its start it starts over elsewhere (``stats``: backtracks,
fibres_restarted): a chain that meets a plane turns away over the contour its stiffness
needs, and no fibre ends anywhere but at a lateral wall.

Selection in rare draws could still pick an extreme bend, so the bending law is truncated
at the angle whose tail probability, summed over all the wad's steps, is
:data:`BEND_TAIL` (1e-3; 36° at the paper's L_p = 50 d, b = d/2, 107° in the smoke box):
bends the chain all but never makes are left out, by drawing the inverse CDF on
(tail, 1] instead of (0, 1], which changes no moment of the law by more than the tail.

Pure Python/numpy; no LAMMPS. A uniform cell list with cells of side d makes each overlap
check look at 27 cells, so the cost is linear in the number of beads.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import PlacementError
from .geometry import beads_on_segment
from .parameters import GenerationParameters
from .wad import Wad
from .wlc import Bender, UniformStream

_RADIUS = 0.5            # bead radius [d]: bead centres keep this distance from the walls
_CONTACT2 = 1.0          # squared contact distance d² between bead centres
_FAILED_STARTS = 1000    # consecutive fibres that cannot start before giving up
_RESTARTS = 100          # starts one fibre gets before it counts as failed
#: Probability, over all the wad's steps together, of the bends the walk leaves out: the
#: bending law is truncated at the angle whose tail holds BEND_TAIL / (number of steps).
BEND_TAIL = 1e-3


#: Tolerance on contour distances [d] (they are sums of b in floating point).
_S_TOLERANCE = 1e-9


class _CellList:
    """Beads on a grid of cells of side d, for overlap checks against all placed beads."""

    def __init__(self, box: tuple[float, float, float], exclusion: float):
        self.n = tuple(max(1, math.ceil(side)) for side in box)
        self.cells: dict[int, list[int]] = {}
        self.x: list[float] = []
        self.y: list[float] = []
        self.z: list[float] = []
        self.fibre: list[int] = []
        self.s: list[float] = []
        self.exclusion = exclusion

    def _key(self, ix: int, iy: int, iz: int) -> int:
        return (ix * self.n[1] + iy) * self.n[2] + iz

    def is_free(self, x: float, y: float, z: float, fibre: int, s: float) -> bool:
        nx, ny, nz = self.n
        ix, iy, iz = int(x), int(y), int(z)
        cells, fx, fy, fz, ff, fs = self.cells, self.x, self.y, self.z, self.fibre, self.s
        # Contour positions are k·b in floating point (4·0.3 − 0.3 = 0.9000000000000001):
        # without the tolerance the neighbour exactly self_exclusion_length away would be
        # checked, and at b = 0.3 d every fibre would be stuck after four beads.
        excl = self.exclusion + _S_TOLERANCE
        for cx in range(max(ix - 1, 0), min(ix + 2, nx)):
            for cy in range(max(iy - 1, 0), min(iy + 2, ny)):
                base = (cx * ny + cy) * nz
                for cz in range(max(iz - 1, 0), min(iz + 2, nz)):
                    for j in cells.get(base + cz, ()):
                        if ff[j] == fibre and s - fs[j] <= excl:
                            continue
                        dx, dy, dz = x - fx[j], y - fy[j], z - fz[j]
                        if dx * dx + dy * dy + dz * dz < _CONTACT2:
                            return False
        return True

    def add(self, x: float, y: float, z: float, fibre: int, s: float) -> None:
        j = len(self.x)
        self.x.append(x)
        self.y.append(y)
        self.z.append(z)
        self.fibre.append(fibre)
        self.s.append(s)
        key = self._key(min(int(x), self.n[0] - 1), min(int(y), self.n[1] - 1),
                        min(int(z), self.n[2] - 1))
        self.cells.setdefault(key, []).append(j)

    def remove_last(self, count: int) -> None:
        """Forget the ``count`` most recently added beads (a discarded fibre)."""
        for _ in range(count):
            j = len(self.x) - 1
            key = self._key(min(int(self.x[j]), self.n[0] - 1),
                            min(int(self.y[j]), self.n[1] - 1),
                            min(int(self.z[j]), self.n[2] - 1))
            self.cells[key].pop()
            for arr in (self.x, self.y, self.z, self.fibre, self.s):
                arr.pop()


def generate_wad(params: GenerationParameters | None = None, **overrides) -> Wad:
    """Generate a wad; ``overrides`` are :class:`GenerationParameters` fields.

    Examples
    --------
    >>> wad = generate_wad(persistence_length=10, total_length=2000, seed=1)
    >>> wad.n_fibres > 0
    True

    Raises
    ------
    PlacementError
        If fibres cannot be started or grown at the requested density.
    """
    if params is None:
        params = GenerationParameters(**overrides)
    elif overrides:
        params = GenerationParameters.from_dict({**params.to_dict(), **overrides})
    return _Generator(params).run()


class _Generator:
    def __init__(self, p: GenerationParameters):
        self.p = p
        self.side = p.box_side
        self.height = p.height
        self.lo, self.hi_xy = _RADIUS, p.box_side - _RADIUS
        self.zlo, self.zhi = _RADIUS, self.height - _RADIUS
        self.u = UniformStream(p.seed)
        n_steps = max(1.0, p.total_length / p.step_length)
        self._bend = Bender(p.step_length, p.persistence_length, self.u,
                            tail=BEND_TAIL / n_steps)
        self.cells = _CellList((self.side, self.side, self.height), p.self_exclusion_length)
        self.centreline: list[tuple[float, float, float]] = []
        self.centreline_fibre: list[int] = []
        self.stats = {"fibres": 0, "fibres_at_wall": 0, "fibres_at_max_length": 0,
                      "fibres_discarded": 0, "fibres_restarted": 0, "backtracks": 0,
                      "redrawn_steps": 0, "redrawn_starts": 0}

    # -- random geometry ------------------------------------------------------------------
    def _start(self):
        """A point on a random lateral wall and an inward direction (uniform hemisphere)."""
        wall = int(4 * self.u()) % 4
        along = self.lo + (self.hi_xy - self.lo) * self.u()
        z = self.zlo + (self.zhi - self.zlo) * self.u()
        cos_n = self.u()                       # uniform cos of the angle to the inward normal
        sin_n = math.sqrt(max(0.0, 1.0 - cos_n * cos_n))
        phi = 2.0 * math.pi * self.u()
        tangential, tz = sin_n * math.cos(phi), sin_n * math.sin(phi)
        if wall == 0:
            return (self.lo, along, z), (cos_n, tangential, tz)
        if wall == 1:
            return (self.hi_xy, along, z), (-cos_n, tangential, tz)
        if wall == 2:
            return (along, self.lo, z), (tangential, cos_n, tz)
        return (along, self.hi_xy, z), (tangential, -cos_n, tz)

    def _step(self, a, t):
        """Propose the next centreline vertex; returns (end, tangent, hit_lateral_wall),
        end None if the step would leave the slab between the top and bottom planes."""
        t = self._bend(t)
        ls = self.p.step_length
        end = [a[0] + ls * t[0], a[1] + ls * t[1], a[2] + ls * t[2]]
        if not self.zlo <= end[2] <= self.zhi:
            return None, t, False
        frac = 1.0
        for k in (0, 1):
            if end[k] < self.lo:
                frac = min(frac, (self.lo - a[k]) / (end[k] - a[k]))
            elif end[k] > self.hi_xy:
                frac = min(frac, (self.hi_xy - a[k]) / (end[k] - a[k]))
        if frac < 1.0:
            end = [a[0] + frac * ls * t[0], a[1] + frac * ls * t[1], a[2] + frac * ls * t[2]]
            end[0] = min(max(end[0], self.lo), self.hi_xy)
            end[1] = min(max(end[1], self.lo), self.hi_xy)
        return tuple(end), t, frac < 1.0

    # -- growth ---------------------------------------------------------------------------
    def _grow_fibre(self, fibre: int, budget: float) -> int:
        """Grow one fibre of at most ``budget`` contour; return its bead count (0: no
        start could be placed, or every regrowth failed)."""
        for _ in range(_RESTARTS):
            n = self._try_fibre(fibre, budget)
            if n is None:
                self.stats["fibres_restarted"] += 1
                continue
            return n
        return 0

    def _try_fibre(self, fibre: int, budget: float) -> int | None:
        """One try at growing a fibre from a new start; its bead count, 0 if no start
        could be placed, None if it could not be grown (its beads are removed again)."""
        p, cells = self.p, self.cells
        b = p.bead_spacing
        for _ in range(p.max_attempts):
            start, t = self._start()
            if cells.is_free(*start, fibre, 0.0):
                break
            self.stats["redrawn_starts"] += 1
        else:
            return 0
        cells.add(*start, fibre, 0.0)
        # The walk so far, one entry per vertex: (vertex, tangent, last bead, contour of
        # the last bead, beads placed); popping entries backtracks the walk.
        path = [(start, t, start, 0.0, 1)]
        max_beads = int(math.floor(budget / b + 1e-9)) + 1
        failures, trouble = 0, 0
        while True:
            a, t, q, s_last, n_beads = path[-1]
            for _ in range(p.max_attempts):
                end, t_new, at_wall = self._step(a, t)
                if end is None:
                    self.stats["redrawn_steps"] += 1
                    continue
                new = beads_on_segment(a, end, q, b)[: max_beads - n_beads]
                if all(cells.is_free(x, y, z, fibre, s_last + (k + 1) * b)
                       for k, (x, y, z) in enumerate(new)):
                    break
                self.stats["redrawn_steps"] += 1
            else:
                # Stuck: go back 2, 4, 8, ... steps and grow again from there; once the
                # whole fibre would go, start over elsewhere.
                failures = failures + 1 if len(path) <= trouble else 1
                trouble = len(path)
                depth = 2 ** failures
                if depth >= len(path):
                    cells.remove_last(n_beads)
                    return None
                self.stats["backtracks"] += 1
                del path[-depth:]
                cells.remove_last(n_beads - path[-1][4])
                continue
            for k, (x, y, z) in enumerate(new):
                cells.add(x, y, z, fibre, s_last + (k + 1) * b)
            n_beads += len(new)
            path.append((end, t_new, new[-1] if new else q, s_last + len(new) * b, n_beads))
            if n_beads >= max_beads:
                ended = "fibres_at_max_length"
                break
            if at_wall:
                ended = "fibres_at_wall"
                break
        if n_beads < 2:
            cells.remove_last(n_beads)
            self.stats["fibres_discarded"] += 1
            return 0
        self.stats[ended] += 1
        self.centreline.extend(v[0] for v in path)
        self.centreline_fibre.extend([fibre] * len(path))
        return n_beads

    def run(self) -> Wad:
        p = self.p
        b = p.bead_spacing
        total = 0.0
        fibre = 0
        failed = 0
        target = p.total_length
        while target - total >= b - 1e-9:
            budget = target - total
            if p.max_fibre_length is not None:
                budget = min(budget, p.max_fibre_length)
            n = self._grow_fibre(fibre, budget)
            if n == 0:
                failed += 1
                if failed >= _FAILED_STARTS:
                    raise PlacementError(
                        f"placed only {total:.6g} of total_length {target:.6g} d: "
                        f"{_FAILED_STARTS} fibres in a row could not start or grow at "
                        f"generation_density {p.generation_density:.4g} d^-2; lower "
                        "generation_density (or increase box_side)")
                continue
            failed = 0
            total += (n - 1) * b
            fibre += 1
        self.stats["fibres"] = fibre
        c = self.cells
        positions = np.column_stack([c.x, c.y, c.z]) if c.x else np.zeros((0, 3))
        return Wad(positions=positions, fibre_id=np.asarray(c.fibre, dtype=np.int64),
                   contour=np.asarray(c.s), box=np.array([self.side, self.side, self.height]),
                   bead_spacing=b,
                   centreline=np.asarray(self.centreline, dtype=float).reshape(-1, 3),
                   centreline_fibre=np.asarray(self.centreline_fibre, dtype=np.int64),
                   parameters=p, stats=dict(self.stats))
