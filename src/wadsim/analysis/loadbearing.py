"""Load-bearing contact analysis of a compression run (paper, sections 2 and 3.1).

:class:`LoadBearingContacts` is an MDAnalysis analysis over a Universe made from the run's
``wad.data`` and its per-frame snapshots (:func:`open_run`); fibres are the Universe's
fragments. For every frame it finds the bead contacts, recomputes their Hertz forces,
checks them against the forces LAMMPS dumped, merges them into fibre crossings
(:mod:`wadsim.analysis.contacts`), keeps the crossings that carry load, and measures the segments
between them (:mod:`wadsim.analysis.segments`). :func:`analyze` runs it on a run folder and writes
the tables every plot and fit reads.

Load-bearing crossings: a crossing carries load when its force exceeds ``threshold`` times
the mean crossing force of the frame (the default, :data:`DEFAULT_THRESHOLD` = 0.05,
drops the rattlers that only graze another fibre) and a floor of ``floor_fraction`` (default
:data:`DEFAULT_FLOOR_FRACTION` = 0.01) times the mean crossing force of the run's reference
frame (the loaded state at ρ0). The floor is what lets a relaxed network carry no load: its
residual contact forces are thousands of times below the reference's but comparable to
each other, so a threshold relative to the frame alone would count them. l_c is also
reported for every threshold in :data:`SENSITIVITY_THRESHOLDS` (``thresholds.csv``), so
the sensitivity is visible. *Geometric* contacts are all crossings, whatever their force.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from MDAnalysis.analysis.base import AnalysisBase

from ..errors import ConsistencyError, FileFormatError, InputError, warn_physics
from ..lammps.datafile import MDANALYSIS_ATOM_STYLE
from ..lammps.dumps import read_atoms_dump, read_pairs_dump
from ..model.beadpairs import near_pairs
from ..model.calibration import FIBRE_DIAMETER
from ..model.hertz import ContactLaw
from ..protocol.compression import CHECK_PREFIX
from ..protocol.frames import physics_warnings
from ..rundir import (CROSSINGS_CSV, NONAFFINITY_CSV, RESULTS_CSV, SEGMENTS_CSV,
                      THRESHOLDS_CSV, RunDir)
from ..validation import check_range
from .contacts import crossing_labels, load_bearing, merge_crossings
from .mechanism import (bond_tangents, bonds_in_segments, match_crossings, material_points,
                        nonaffine_displacements, nonaffinity, orientation_summary,
                        orientation_tensor,
                        reference_rates)
from .segments import (NETWORKS, SEGMENT_COLUMNS, contact_points, count_length,
                       exponential_test, mean_length, segments)

DEFAULT_THRESHOLD = 0.05
#: Two load-bearing crossings of consecutive frames are one contact when they join the same
#: fibres within this distance [d] along each: a fibre diameter, far more than a quasi-static
#: frame moves a contact along a fibre, far less than the spacing of contacts (l_c > 2 d).
DEFAULT_MATCH_TOLERANCE = 1.0
DEFAULT_FLOOR_FRACTION = 0.01
SENSITIVITY_THRESHOLDS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
#: Force agreement asked of the snapshot's Hertz forces against LAMMPS' own: positions
#: round-trip exactly at %.17g, so only the rounding of r (~1e-16) differs, which moves F
#: by 1.5e-16·F/δ; 1e-6 relative holds for every overlap δ above ~1e-10 d, and the floor
#: (1e-9 of the frame's largest force) covers the shallower ones.
FORCE_RTOL = 1e-6
FORCE_FLOOR = 1e-9
#: Pairs whose centre distance is this close to d may be in contact for one code and not
#: the other by rounding; their force is < 1e-17 and they are left out of the comparison.
AMBIGUOUS_GAP = 1e-12


class LoadBearingContacts(AnalysisBase):
    """Crossings, load-bearing contacts and segment lengths of every frame.

    Parameters
    ----------
    atoms : MDAnalysis.AtomGroup
        Every bead of the wad, in wad order (``universe.atoms``); its fragments are the
        fibres, each a chain of beads bonded in contour order.
    contour : (N,) array
        Contour position s of every bead along its fibre [d] (``Wad.contour``).
    law : ContactLaw
        The model's bead-pair Hertz law (``ContactLaw.from_coefficients``).
    bead_spacing : float
        b [d]; sets the merge distance d + b/√2 (:mod:`wadsim.analysis.contacts`).
    threshold : float
        Load-bearing threshold relative to the frame's mean crossing force. [0, 10]
    reference_frame : int or None
        Trajectory index of the run's reference frame (the loaded state at ρ0): a
        load-bearing crossing must also exceed ``floor_fraction`` × its mean crossing force
        (computed from that frame before the others, whichever frames are run).
    floor_fraction : float
        See ``reference_frame``. [0, 1]
    force_floor : float or None
        An absolute floor [E_f·d²] instead, for trajectories without a reference frame
        (hand-made ones). Without either, the floor is 0.
    thresholds : sequence of float
        Thresholds for the sensitivity table.
    full_precision : bool
        Read every frame's coordinates again in float64 from its dump file (one frame per
        file, as wadsim runs write them) instead of MDAnalysis' float32; they are checked
        to be the same frame. Needed for forces: see :mod:`wadsim.lammps.dumps`.
    pair_dumps : sequence of path or None
        LAMMPS' per-contact dump of each trajectory frame; when given, every frame's bead
        contacts and forces must match LAMMPS' (same pairs, forces within 1e-6 relative)
        and so must the load-bearing crossings built from either; a mismatch raises
        :class:`~wadsim.errors.ConsistencyError`.
    exponential_samples : int
        Bootstrap samples of the exponential test (0: no test).
    punch_gaps : sequence of float or None
        The punch gap h [d] of each trajectory frame, for the nonaffinity (the affine map
        scales z about the bottom punch by the gap ratio); None: no nonaffinity.
    match_tolerance : float
        Crossings of consecutive frames are one contact within this [d] on each fibre.
    distributions : bool
        Also keep each frame's per-bead nonaffinity (``results.nonaffinity``; needs
        ``punch_gaps``): a row per bead and frame, so for large wads only on request.

    Attributes
    ----------
    results.frames : pandas.DataFrame
        One row per analysed frame: ``frame`` (trajectory index), ``step``,
        ``n_bead_contacts``, ``n_geom_contacts``, ``n_load_contacts``, ``n_self_contacts``
        (load-bearing ones of a fibre with itself), ``mean_crossing_force_over_Efd2``,
        ``lc_over_d`` and ``lc_geom_over_d`` (mean segment length between load-bearing /
        all crossings, NaN without segments), ``lc_count_over_d`` and
        ``lc_geom_count_over_d`` (total length / contact points), ``n_segments``,
        ``n_dangling``, ``dangling_mean_over_d``, ``segment_cv`` and ``expon_pvalue``
        (load-bearing segments against an exponential law), ``lammps_checked``; and the
        mechanism (:mod:`wadsim.analysis.mechanism`): ``orientation_zz``,
        ``orientation_max`` (all fibre) and ``..._load`` (load-bearing segments);
        since the previous analysed frame, ``nonaffinity`` (beads), ``nonaffinity_load``
        (the load-bearing crossings' material points; both need ``punch_gaps``) and the
        load-bearing crossings ``n_kept``, ``n_formed``, ``n_lost``.
    results.segments : pandas.DataFrame
        Every segment: ``frame, network ("load" | "geometric")`` and
        :data:`wadsim.analysis.segments.SEGMENT_COLUMNS` (contour positions and length [d]).
    results.crossings : pandas.DataFrame
        Every crossing: ``frame`` and :data:`wadsim.analysis.contacts.CROSSING_COLUMNS`, plus
        ``load_bearing``.
    results.thresholds : pandas.DataFrame
        ``frame, threshold, n_load_contacts, lc_over_d, lc_count_over_d``.
    results.nonaffinity : pandas.DataFrame or None
        With ``distributions``: ``frame, bead`` (index in the wad), ``fibre`` and
        ``nonaffinity`` = |u − u_aff|²/⟨|u_aff|²⟩ since the previous frame
        (:func:`~wadsim.analysis.mechanism.nonaffine_displacements`; its mean over a
        frame is that frame's ``nonaffinity``).
    """

    def __init__(self, atoms, contour, law: ContactLaw, bead_spacing: float, *,
                 threshold: float = DEFAULT_THRESHOLD, reference_frame: int | None = None,
                 floor_fraction: float = DEFAULT_FLOOR_FRACTION,
                 force_floor: float | None = None, thresholds=SENSITIVITY_THRESHOLDS,
                 full_precision: bool = True, pair_dumps=None, exponential_samples: int = 199,
                 punch_gaps=None, match_tolerance: float = DEFAULT_MATCH_TOLERANCE,
                 distributions: bool = False, verbose: bool = False):
        super().__init__(atoms.universe.trajectory, verbose=verbose)
        self.atoms = atoms
        self.law = law
        self.bead_spacing = float(bead_spacing)
        self.threshold = check_range("threshold", threshold, 0.0, 10.0)
        self.floor_fraction = check_range("floor_fraction", floor_fraction, 0.0, 1.0)
        if reference_frame is not None and force_floor is not None:
            raise InputError("give reference_frame (the floor is floor_fraction times its "
                             "mean crossing force) or force_floor, not both")
        n_frames = len(self._trajectory)
        if reference_frame is not None and not (isinstance(reference_frame, (int, np.integer))
                                                and 0 <= reference_frame < n_frames):
            raise InputError(f"reference_frame must be a trajectory frame, 0..{n_frames - 1}, "
                             f"got {reference_frame!r}")
        self.reference_frame = None if reference_frame is None else int(reference_frame)
        self.force_floor = None if force_floor is None else check_range(
            "force_floor", force_floor, 0.0, float("inf"), unit=" E_f·d²")
        self.thresholds = tuple(check_range("thresholds", t, 0.0, 10.0) for t in thresholds)
        self.full_precision = bool(full_precision)
        self.pair_dumps = None if pair_dumps is None else [Path(p) for p in pair_dumps]
        if self.pair_dumps is not None and len(self.pair_dumps) != len(self._trajectory):
            raise InputError(f"pair_dumps has {len(self.pair_dumps)} files for a trajectory "
                             f"of {len(self._trajectory)} frames")
        if law.friction > 0 and self.pair_dumps is None:
            raise InputError("pair_dumps are needed with friction: a frictional contact's "
                             "tangential force depends on its history, which only LAMMPS' "
                             "contact dumps hold")
        self.exponential_samples = int(exponential_samples)
        self.punch_gaps = None if punch_gaps is None else np.asarray(punch_gaps, dtype=float)
        if self.punch_gaps is not None and len(self.punch_gaps) != len(self._trajectory):
            raise InputError(f"punch_gaps has {len(self.punch_gaps)} values for a trajectory "
                             f"of {len(self._trajectory)} frames")
        self.match_tolerance = check_range("match_tolerance", match_tolerance, 0.0, 1e3,
                                           unit=" d")
        self.distributions = bool(distributions)
        self.contour = np.asarray(contour, dtype=float)
        if len(self.contour) != len(atoms):
            raise InputError(f"contour has {len(self.contour)} values for {len(atoms)} atoms")
        self.fibre_id, self.fibre_start, self.fibre_end = _fibres(atoms, self.contour)
        self.total_length = float(np.sum(self.fibre_end - self.fibre_start))
        self._first_bead = np.searchsorted(self.fibre_id,
                                           np.arange(self.fibre_id[-1] + 2))

    # -- AnalysisBase hooks -------------------------------------------------------------
    def _prepare(self):
        self._rows, self._segments, self._crossings, self._thresholds = [], [], [], []
        self._previous = None          # (positions, load-bearing crossings, gap)
        self._nonaffine = []
        self.results.force_floor = self._floor()

    def _floor(self) -> float:
        """The force floor of load-bearing crossings [E_f·d²] (see the parameters)."""
        if self.force_floor is not None:
            return self.force_floor
        if self.reference_frame is None or self.floor_fraction == 0:
            return 0.0
        ts = self._trajectory[self.reference_frame]
        *_, crossings, _ = self._contacts(int(ts.data.get("step", ts.frame)), ts.frame)
        scale = float(crossings["force_over_Efd2"].mean()) if len(crossings) else float("nan")
        return self.floor_fraction * scale if np.isfinite(scale) else 0.0

    def _contacts(self, step: int, frame: int):
        """Positions, near pairs, contact mask, contact forces, crossing labels and
        crossings of the current trajectory frame, and LAMMPS' forces of the contacts
        where they had to be read (with friction; else None).

        The forces are the Hertz law's of the snapshot, along the line of centres; with
        friction plus LAMMPS' tangential force of each contact, from the frame's contact
        dump (:meth:`_frictional_forces`). :meth:`_check_lammps` checks the normal parts
        against LAMMPS' own, with friction or without."""
        positions = self._positions(step)
        pairs, is_contact = near_pairs(positions, self.fibre_id, self.contour,
                                       self.bead_spacing, diameter=self.law.diameter)
        labels = crossing_labels(pairs, self.fibre_id)
        forces = self.law.forces(positions, pairs.i[is_contact], pairs.j[is_contact])
        lammps = None
        if self.law.friction > 0:
            path = self.pair_dumps[frame]
            lammps, tangential = self._lammps_forces(path, frame, step, positions, pairs,
                                                     is_contact)
            forces = self._frictional_forces(f"frame {frame} (step {step}), {path.name}",
                                             forces, tangential)
        crossings = merge_crossings(pairs, is_contact, forces, labels, self.fibre_id,
                                    self.contour, positions, self.law.diameter)
        return positions, pairs, is_contact, forces, labels, crossings, lammps

    def _single_frame(self):
        frame = self._ts.frame
        step = int(self._ts.data.get("step", frame))
        floor = self.results.force_floor
        positions, pairs, is_contact, forces, labels, crossings, lammps = \
            self._contacts(step, frame)
        crossings["load_bearing"] = load_bearing(crossings["force_over_Efd2"].to_numpy(),
                                                 self.threshold, floor)
        checked = False
        if self.pair_dumps is not None:
            self._check_lammps(self.pair_dumps[frame], frame, step, positions,
                               pairs, is_contact, forces, labels, crossings, lammps)
            checked = True

        load = crossings[crossings["load_bearing"].to_numpy()]
        seg, dangling = segments(*contact_points(load), self.fibre_start, self.fibre_end)
        geo_seg, _ = segments(*contact_points(crossings), self.fibre_start, self.fibre_end)
        lengths = seg["length_over_d"].to_numpy()
        cv, pvalue = exponential_test(lengths, n_samples=self.exponential_samples) \
            if self.exponential_samples else (float("nan"), float("nan"))
        self._rows.append({
            "frame": frame, "step": step, "n_bead_contacts": int(is_contact.sum()),
            "n_geom_contacts": len(crossings), "n_load_contacts": len(load),
            "n_self_contacts": int((load["fibre_a"] == load["fibre_b"]).sum()),
            "mean_crossing_force_over_Efd2": float(crossings["force_over_Efd2"].mean())
            if len(crossings) else float("nan"),
            "lc_over_d": mean_length(lengths),
            "lc_geom_over_d": mean_length(geo_seg["length_over_d"].to_numpy()),
            "lc_count_over_d": count_length(self.total_length, len(load)),
            "lc_geom_count_over_d": count_length(self.total_length, len(crossings)),
            "n_segments": len(seg), "n_dangling": len(dangling),
            "dangling_mean_over_d": mean_length(dangling["length_over_d"].to_numpy()),
            "segment_cv": cv, "expon_pvalue": pvalue, "lammps_checked": checked,
            **self._mechanism(frame, positions, load, seg),
        })
        for network, table in zip(NETWORKS, (seg, geo_seg)):
            self._segments.append(table.assign(frame=frame, network=network))
        self._crossings.append(crossings.assign(frame=frame))
        force = crossings["force_over_Efd2"].to_numpy()
        for t in self.thresholds:
            mask = load_bearing(force, t, floor)
            tseg, _ = segments(*contact_points(crossings[mask]), self.fibre_start,
                               self.fibre_end)
            self._thresholds.append({
                "frame": frame, "threshold": t, "n_load_contacts": int(mask.sum()),
                "lc_over_d": mean_length(tseg["length_over_d"].to_numpy()),
                "lc_count_over_d": count_length(self.total_length, int(mask.sum()))})

    def _mechanism(self, frame: int, positions: np.ndarray, load: pd.DataFrame,
                   seg: pd.DataFrame) -> dict:
        """Orientation of all fibre and of the load-bearing segments; nonaffinity and
        contact kinetics since the previous analysed frame (:mod:`.mechanism`)."""
        tangents, first = bond_tangents(positions, self.fibre_id)
        in_load = bonds_in_segments(first, self.fibre_id, self.contour, seg)
        zz, top = orientation_summary(orientation_tensor(tangents))
        zz_load, top_load = orientation_summary(orientation_tensor(tangents[in_load]))
        row = {"orientation_zz": zz, "orientation_max": top, "orientation_zz_load": zz_load,
               "orientation_max_load": top_load, "nonaffinity": np.nan,
               "nonaffinity_load": np.nan, "n_kept": np.nan, "n_formed": np.nan,
               "n_lost": np.nan}
        gap = np.nan if self.punch_gaps is None else float(self.punch_gaps[frame])
        if self._previous is not None:
            before, before_load, gap_before = self._previous
            kept, formed, lost = match_crossings(before_load, load, self.match_tolerance)
            row.update(n_kept=kept, n_formed=formed, n_lost=lost)
            if np.isfinite(gap) and np.isfinite(gap_before):
                fibre, s = contact_points(load)
                row["nonaffinity"] = nonaffinity(before, positions, gap_before, gap)
                if self.distributions:
                    self._nonaffine.append(pd.DataFrame({
                        "frame": frame, "bead": np.arange(len(positions)),
                        "fibre": self.fibre_id, "nonaffinity": nonaffine_displacements(
                            before, positions, gap_before, gap)}))
                row["nonaffinity_load"] = nonaffinity(
                    material_points(before, self._first_bead, self.bead_spacing, fibre, s),
                    material_points(positions, self._first_bead, self.bead_spacing, fibre,
                                    s), gap_before, gap)
        self._previous = (positions, load, gap)
        return row

    def _conclude(self):
        seg_cols = ["frame", "network", *SEGMENT_COLUMNS]
        self.results.frames = pd.DataFrame(self._rows)
        self.results.segments = pd.concat(self._segments, ignore_index=True)[seg_cols] \
            if self._segments else pd.DataFrame(columns=seg_cols)
        self.results.crossings = pd.concat(self._crossings, ignore_index=True) \
            if self._crossings else pd.DataFrame()
        if len(self.results.crossings):
            cols = ["frame"] + [c for c in self.results.crossings.columns if c != "frame"]
            self.results.crossings = self.results.crossings[cols]
        self.results.thresholds = pd.DataFrame(self._thresholds)
        self.results.nonaffinity = None if not self.distributions else \
            pd.concat(self._nonaffine, ignore_index=True) if self._nonaffine else \
            pd.DataFrame(columns=["frame", "bead", "fibre", "nonaffinity"])

    # -- helpers ------------------------------------------------------------------------
    def _positions(self, step: int) -> np.ndarray:
        approx = self.atoms.positions.astype(np.float64)
        if not self.full_precision:
            return approx
        path = getattr(self._trajectory, "filename", None)
        if path is None:
            raise InputError("full_precision needs a trajectory read from LAMMPS dump files; "
                             "pass full_precision=False for an in-memory trajectory")
        snap = read_atoms_dump(path)
        if snap.step != step or len(snap.positions) != len(self.atoms.universe.atoms):
            raise FileFormatError(f"{path} holds step {snap.step} ({len(snap.positions)} "
                                  f"atoms), not the frame MDAnalysis read (step {step})")
        positions = snap.positions[self.atoms.indices]
        # float32 keeps 24 bits: the two reads of one frame agree to 2^-23 relative.
        scale = 2.0**-22 * max(1.0, float(np.abs(positions).max()))
        if np.max(np.abs(positions - approx)) > scale:
            raise FileFormatError(f"{path}: coordinates differ from those MDAnalysis read "
                                  "for the same frame")
        return positions

    def _lammps_forces(self, path: Path, frame: int, step: int, positions, pairs,
                       is_contact) -> tuple[np.ndarray, np.ndarray | None]:
        """LAMMPS' whole force on bead i of each of our contact pairs and its tangential
        part (None without friction), from the frame's contact dump, after checking that
        both list the same contacts."""
        lmp = read_pairs_dump(path)
        where = f"frame {frame} (step {step}), {path.name}"
        if lmp.step != step:
            raise ConsistencyError(f"{where}: the contact dump is step {lmp.step}")
        d = self.law.diameter
        n = len(positions)
        ours_key = pairs.i[is_contact] * n + pairs.j[is_contact]
        ours_ok = np.abs(pairs.distance[is_contact] - d) > AMBIGUOUS_GAP
        in_range = lmp.distance < d
        lmp_key = lmp.i * n + lmp.j
        lmp_ok = np.abs(lmp.distance - d) > AMBIGUOUS_GAP
        only_ours = np.setdiff1d(ours_key[ours_ok], lmp_key[in_range])
        only_lmp = np.setdiff1d(lmp_key[in_range & lmp_ok], ours_key)
        if len(only_ours) or len(only_lmp):
            example = (only_ours if len(only_ours) else only_lmp)[0]
            raise ConsistencyError(
                f"{where}: {len(only_ours)} bead contacts found only in the snapshot and "
                f"{len(only_lmp)} only in LAMMPS' dump (e.g. atoms {example // n + 1} and "
                f"{example % n + 1})")
        # Both key lists are sorted by (i, j); match LAMMPS' rows to ours.
        lmp_forces = np.zeros((len(ours_key), 3))
        tangential = None if lmp.tangential is None else np.zeros_like(lmp_forces)
        if len(lmp_key):
            row = np.minimum(np.searchsorted(lmp_key, ours_key), len(lmp_key) - 1)
            found = lmp_key[row] == ours_key
            lmp_forces[found] = lmp.force[row[found]]
            if tangential is not None:
                tangential[found] = lmp.tangential[row[found]]
        return lmp_forces if tangential is None else lmp_forces + tangential, tangential

    def _compare_forces(self, where: str, pairs, is_contact, forces, lmp_forces) -> None:
        err = np.linalg.norm(forces - lmp_forces, axis=1)
        ref = np.linalg.norm(lmp_forces, axis=1)
        floor = FORCE_FLOOR * (ref.max() if len(ref) else 0.0)
        bad = err > FORCE_RTOL * ref + floor
        if np.any(bad):
            k = int(np.argmax(np.where(bad, err / np.maximum(ref, floor + 1e-300), 0)))
            raise ConsistencyError(
                f"{where}: {int(bad.sum())} contact forces differ from LAMMPS' by more than "
                f"{FORCE_RTOL:g} relative (worst: atoms {pairs.i[is_contact][k] + 1} and "
                f"{pairs.j[is_contact][k] + 1}, {forces[k].tolist()} vs "
                f"{lmp_forces[k].tolist()})")

    def _frictional_forces(self, where: str, normal: np.ndarray,
                           tangential: np.ndarray | None) -> np.ndarray:
        """The contact forces of a frictional frame: the snapshot's Hertz force
        ``normal`` plus LAMMPS' tangential force of each contact (from its contact dump),
        which must lie within the Coulomb cone, at most μ times the normal force (1e-9 for
        the rounding of the cap)."""
        if tangential is None:
            raise FileFormatError(f"{where}: the run has friction but its contact dump "
                                  "has no tangential forces")
        across = np.linalg.norm(tangential, axis=1)
        cone = self.law.friction * np.linalg.norm(normal, axis=1)
        outside = across > cone * (1 + 1e-9) + FORCE_FLOOR * (cone.max() if len(cone) else 0)
        if np.any(outside):
            raise ConsistencyError(
                f"{where}: {int(outside.sum())} contacts carry a tangential force above "
                f"friction {self.law.friction:g} times their normal force")
        return normal + tangential

    def _check_lammps(self, path: Path, frame: int, step: int, positions, pairs,
                      is_contact, forces, labels, crossings, lmp_forces=None) -> None:
        """Same contact pairs, same forces and same load-bearing crossings as LAMMPS
        (with friction, ``forces`` hold LAMMPS' tangential parts already, so this checks
        their normal parts). ``lmp_forces``: LAMMPS' forces if already read
        (:meth:`_contacts`), else they are read from ``path``."""
        where = f"frame {frame} (step {step}), {path.name}"
        d = self.law.diameter
        if lmp_forces is None:
            lmp_forces, _ = self._lammps_forces(path, frame, step, positions, pairs,
                                                is_contact)
        self._compare_forces(where, pairs, is_contact, forces, lmp_forces)
        lmp_crossings = merge_crossings(pairs, is_contact, lmp_forces, labels, self.fibre_id,
                                        self.contour, positions, d)
        lmp_load = load_bearing(lmp_crossings["force_over_Efd2"].to_numpy(), self.threshold,
                                self.results.force_floor)
        same = (len(lmp_crossings) == len(crossings)
                and np.array_equal(lmp_crossings[["fibre_a", "fibre_b"]].to_numpy(),
                                   crossings[["fibre_a", "fibre_b"]].to_numpy())
                and np.array_equal(lmp_load, crossings["load_bearing"].to_numpy()))
        if not same:
            raise ConsistencyError(f"{where}: load-bearing crossings from the snapshot "
                                   "differ from those built from LAMMPS' forces")


def _fibres(atoms, contour: np.ndarray):
    """Fibre index of every bead (its fragment), and each fibre's contour range."""
    if len(atoms) == 0:
        raise InputError("the analysis needs at least one bead")
    if np.any(np.diff(atoms.indices) <= 0):
        raise InputError("atoms must be in wad order (sorted by index)")
    frag = np.asarray(atoms.fragindices, dtype=np.int64)
    _, fibre_id = np.unique(frag, return_inverse=True)
    fibre_id = fibre_id.astype(np.int64)
    if np.any(np.diff(fibre_id) < 0) or np.any(np.diff(fibre_id) > 1):
        raise InputError("each fibre (fragment) must be a contiguous run of atoms")
    same = np.diff(fibre_id) == 0
    if np.any(np.diff(contour)[same] <= 0):
        raise InputError("contour positions must increase along every fibre")
    first = np.concatenate([[True], ~same])
    last = np.concatenate([~same, [True]])
    return fibre_id, contour[first], contour[last]


# -- run folders -------------------------------------------------------------------------

#: Columns of results.csv, in order (units in the names: d = 1, E_f = 1, τ = d·√(ρ_f/E_f)).
RESULT_COLUMNS = (
    "frame", "stage", "cycle", "step", "t_over_tau", "h_over_d", "rho_d2", "rho_over_onset", "phi",
    "S_over_Ef",
    "S_top_over_Ef", "S_bottom_over_Ef", "force_mismatch", "settled", "ke_over_elastic",
    "elastic_energy_over_Efd3", "n_bead_contacts", "n_load_contacts", "lc_over_d",
    "n_geom_contacts", "lc_geom_over_d", "lc_count_over_d", "lc_geom_count_over_d",
    "rho_lc_d", "rho_lc2", "rho_x_d3", "xi_over_d", "n_segments", "n_dangling",
    "dangling_mean_over_d", "n_self_contacts", "segment_cv", "expon_pvalue",
    "mean_crossing_force_over_Efd2", "load_force_floor_over_Efd2",
    # The mechanism (wadsim.analysis.mechanism), since the previous frame:
    "nonaffinity", "nonaffinity_load", "orientation_zz", "orientation_max",
    "orientation_zz_load", "orientation_max_load", "n_kept", "n_formed", "n_lost",
    "formation_rate_d2", "net_rate_d2", "random_contact_rate_d2", "lc_regime_rate_d2",
    # The run's frames from rho0 on held again with another relaxation (protocol_check):
    "force_residual", "hold_steps", "hold_end", "wave_period_over_tau",
    "hold_over_wave_period", "S_check_over_Ef", "lc_check_over_d",
    "settled_check", "S_protocol_uncertainty_over_Ef", "lc_protocol_uncertainty_over_d")
#: Columns of the protocol check (:func:`protocol_check`).
CHECK_COLUMNS = ("frame", "S_check_over_Ef", "lc_check_over_d", "settled_check")


def _universe(run_dir: RunDir, atom_dumps: list[Path]):
    """The Universe of ``run_dir``'s data file with ``atom_dumps`` as its trajectory."""
    import MDAnalysis as mda

    record, wad = run_dir.record(), run_dir.wad()
    for path in atom_dumps:
        # MDAnalysis meets a truncated or binary dump with EOFError, or later with an
        # AttributeError of its ChainReader: read each with wadsim's own reader first,
        # which names the file.
        read_atoms_dump(path)
    universe = mda.Universe(str(run_dir.data), [str(p) for p in atom_dumps],
                            format="LAMMPSDUMP", dt=float(record.timestep),
                            atom_style=MDANALYSIS_ATOM_STYLE[record.coefficients.representation])
    if len(universe.atoms) != wad.n_beads:
        raise FileFormatError(f"{run_dir.data} has {len(universe.atoms)} atoms, the wad "
                              f"{wad.n_beads}")
    return universe


def _snapshots(run_dir: RunDir, frames: pd.DataFrame, prefix: str = "") -> tuple[list, list]:
    atoms = [run_dir.snapshot(prefix + "atoms", k) for k in frames["frame"]]
    pairs = [run_dir.snapshot(prefix + "contacts", k) for k in frames["frame"]]
    missing = [p for p in atoms + pairs if not p.is_file()]
    if missing:
        raise FileFormatError(f"snapshot {missing[0]} is missing ({len(missing)} in all)")
    return atoms, pairs


def open_run(out: str | os.PathLike, *, threshold: float = DEFAULT_THRESHOLD,
             floor_fraction: float = DEFAULT_FLOOR_FRACTION, **options):
    """The Universe of a complete run folder (``wad.data`` + ``frames/atoms.*.dump``), its
    frames table, and the analysis that :func:`analyze` runs on it: the same threshold, the
    same force floor (``floor_fraction`` × the reference frame's mean crossing force) and
    LAMMPS' contact dumps to check against. ``options`` go to :class:`LoadBearingContacts`.
    Returns ``(universe, frames, analysis)``; call ``analysis.run()``."""
    run_dir = RunDir(out)
    run_dir.require_complete()
    run_dir.check_inputs()
    record = run_dir.record()
    frames = run_dir.frames()
    atoms, pairs = _snapshots(run_dir, frames)
    wad = run_dir.wad()
    coeffs = record.coefficients
    universe = _universe(run_dir, atoms)
    reference = np.flatnonzero(frames["stage"].to_numpy() == "reference")
    analysis = LoadBearingContacts(
        universe.atoms, wad.contour, ContactLaw.from_coefficients(coeffs), wad.bead_spacing,
        threshold=threshold, floor_fraction=floor_fraction,
        reference_frame=int(reference[0]) if len(reference) else None, pair_dumps=pairs,
        punch_gaps=frames["h_over_d"].to_numpy(), **options)
    return universe, frames, analysis


def protocol_check(out: str | os.PathLike, analysis: "LoadBearingContacts",
                   threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame | None:
    """The run's protocol check (scene key ``protocol_check``): for every frame held
    again with the other relaxation method, its S (mean of the two punches), l_c and
    whether it settled (:data:`CHECK_COLUMNS`); None for a run without one.

    The check's snapshots are analysed exactly as the run's: the same threshold and the
    same absolute force floor (``analysis``, already run, gives it), against LAMMPS' own
    contact dumps."""
    run_dir = RunDir(out)
    check = run_dir.check_frames()
    if check is None:
        return None
    atoms, pairs = _snapshots(run_dir, check, prefix=CHECK_PREFIX)
    universe = _universe(run_dir, atoms)
    wad = run_dir.wad()
    again = LoadBearingContacts(
        universe.atoms, wad.contour, ContactLaw.from_coefficients(run_dir.record().coefficients),
        wad.bead_spacing, threshold=threshold, force_floor=analysis.results.force_floor,
        pair_dumps=pairs, exponential_samples=0, thresholds=())
    again.run()
    structure = again.results.frames
    if not np.array_equal(structure["step"].to_numpy(), check["step"].to_numpy()):
        raise FileFormatError("the protocol check's snapshots do not match its frames table")
    return pd.DataFrame({
        "frame": check["frame"].to_numpy(),
        "S_check_over_Ef": 0.5 * (check["S_top_over_Ef"] + check["S_bottom_over_Ef"]).to_numpy(),
        "lc_check_over_d": structure["lc_over_d"].to_numpy(),
        "settled_check": check["settled"].to_numpy()})


def results_table(frames: pd.DataFrame, analysis: "LoadBearingContacts",
                  check: pd.DataFrame | None = None,
                  onset_density: float | None = None) -> pd.DataFrame:
    """Join the run's frames table (punch forces, density) with the structure of each
    frame that ``analysis`` (run on every frame) found, matched by step: a snapshot of
    another run cannot slip in. The results table of :func:`analyze` (results.csv).

    Formation rates are per unit density increase [d²] since the previous frame: of the
    load-bearing crossings formed (``formation_rate_d2``), net (``net_rate_d2``), and the
    two references of :func:`wadsim.analysis.mechanism.reference_rates`.

    With the protocol check (``check``, :func:`protocol_check`), each checked frame's
    protocol uncertainty is half the difference between the two holds, |S − S_check|/2
    and |l_c − l_c,check|/2: where the frictionless wad has no unique equilibrium within a
    hold, the two relaxations end in different states, and this is how far apart.

    ``rho_over_onset`` is ρ over ``onset_density``, the load-bearing onset ρ0 was set
    from (NaN without one). A pure join of what it is given: :func:`run_results` gives it
    a run folder's check and onset."""
    structure = analysis.results.frames
    force_floor, total_length = analysis.results.force_floor, analysis.total_length
    if len(frames) != len(structure) or not np.array_equal(frames["step"].to_numpy(),
                                                           structure["step"].to_numpy()):
        raise FileFormatError("the snapshots' steps do not match the frames table: the "
                              "folder mixes frames of different runs")
    t = structure.drop(columns=["frame", "step", "lammps_checked"]).reset_index(drop=True)
    f = frames.reset_index(drop=True)
    rho = f["rho_d2"].to_numpy()
    lc = t["lc_over_d"].to_numpy()
    elastic = f["elastic_energy_over_Efd3"].to_numpy()
    n_load = t["n_load_contacts"].to_numpy(dtype=float)
    d_rho = np.r_[np.nan, np.diff(rho)]
    random_rate, _ = reference_rates(total_length, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_rho = np.where(d_rho > 0, d_rho, np.nan)     # the relaxed frame: no compression
        table = pd.DataFrame({
            **{c: f[c] for c in ("frame", "stage", "cycle", "step", "t_over_tau",
                                 "h_over_d", "rho_d2")},
            "phi": rho * np.pi * FIBRE_DIAMETER**2 / 4,
            "S_over_Ef": 0.5 * (f["S_top_over_Ef"] + f["S_bottom_over_Ef"]),
            **{c: f[c] for c in ("S_top_over_Ef", "S_bottom_over_Ef", "force_mismatch",
                                 "settled")},
            "ke_over_elastic": np.where(elastic > 0, f["ke_over_Efd3"] / elastic, np.nan),
            "elastic_energy_over_Efd3": elastic,
            **{c: t[c] for c in t.columns},
            "rho_lc_d": rho * lc, "rho_lc2": rho * lc**2, "rho_x_d3": rho / lc,
            "xi_over_d": np.cbrt(lc / rho), "load_force_floor_over_Efd2": force_floor,
            "formation_rate_d2": t["n_formed"].to_numpy(dtype=float) / d_rho,
            "net_rate_d2": np.r_[np.nan, np.diff(n_load)] / d_rho,
            "random_contact_rate_d2": random_rate,
            "lc_regime_rate_d2": [reference_rates(total_length, n, r)[1]
                                  for n, r in zip(n_load, rho)],
            **{c: f[c] for c in ("force_residual", "hold_steps", "hold_end",
                                 "wave_period_over_tau", "hold_over_wave_period")},
        })
    if check is None:
        check = pd.DataFrame({c: pd.Series(dtype=float) for c in CHECK_COLUMNS})
    table["rho_over_onset"] = rho / onset_density if onset_density else np.nan
    table = table.merge(check, on="frame", how="left", validate="one_to_one")
    table["S_protocol_uncertainty_over_Ef"] = 0.5 * (table["S_over_Ef"]
                                                     - table["S_check_over_Ef"]).abs()
    table["lc_protocol_uncertainty_over_d"] = 0.5 * (table["lc_over_d"]
                                                     - table["lc_check_over_d"]).abs()
    return table[list(RESULT_COLUMNS)]


def run_results(out: str | os.PathLike, frames: pd.DataFrame,
                analysis: "LoadBearingContacts") -> pd.DataFrame:
    """The results table of the run folder ``out`` (``results.csv``): :func:`results_table`
    of its ``frames`` and ``analysis`` (:func:`open_run`'s, already run), joined with the
    run's protocol check (a second analysis, of the check's own snapshots, with the same
    threshold and force floor) and the onset its build record gives."""
    check = protocol_check(out, analysis, analysis.threshold)
    onset = (RunDir(out).record().onset or {}).get("density")
    return results_table(frames, analysis, check=check, onset_density=onset)


def analyze(out: str | os.PathLike, *, threshold: float = DEFAULT_THRESHOLD,
            floor_fraction: float = DEFAULT_FLOOR_FRACTION, verbose: bool = False,
            warn: bool = True, distributions: bool = False) -> pd.DataFrame:
    """Analyse every frame of the complete run in ``out`` (:func:`open_run`'s analysis)
    and write, atomically, ``results.csv`` (one row per frame, :data:`RESULT_COLUMNS`),
    ``segments.csv``, ``crossings.csv`` and ``thresholds.csv``, and with
    ``distributions`` ``nonaffinity.csv`` (each bead's nonaffinity in each frame; an
    analysis without it removes an older one). Returns the results table.

    S_over_Ef is the mean of the two punch stresses (their mismatch is a column). With
    ``warn``, frames that are not quasi-static and a reference state that bears no load
    are reported as :class:`~wadsim.errors.PhysicsWarning`.
    """
    run_dir = RunDir(out)
    with run_dir.lock("wadsim analyze"):
        _, frames, analysis = open_run(out, threshold=threshold,
                                       floor_fraction=floor_fraction,
                                       distributions=distributions)
        analysis.run(verbose=verbose)
        res = analysis.results
        table = run_results(out, frames, analysis)
        # Trajectory index → the run's frame number (they coincide for a whole run).
        record = dict(zip(res.frames["frame"], frames["frame"]))
        # One set: results.csv never stands beside detail tables of another analysis.
        details = [(SEGMENTS_CSV, res.segments), (CROSSINGS_CSV, res.crossings),
                   (THRESHOLDS_CSV, res.thresholds)]
        if distributions:
            details.append((NONAFFINITY_CSV, res.nonaffinity))
        else:                      # a distribution of another analysis must not stay
            run_dir.table(NONAFFINITY_CSV).unlink(missing_ok=True)
        run_dir.write_tables({
            RESULTS_CSV: table,
            **{name: detail.assign(frame=detail["frame"].map(record))
               for name, detail in details}})
    if warn:
        for message in physics_warnings(table):
            warn_physics(message)
    return table


__all__ = ["LoadBearingContacts", "open_run", "analyze", "results_table", "run_results",
           "DEFAULT_THRESHOLD", "DEFAULT_FLOOR_FRACTION", "SENSITIVITY_THRESHOLDS",
           "RESULT_COLUMNS"]
