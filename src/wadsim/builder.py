"""``wadsim build``: a scene → the files of a compression run in one folder.

Everything is computed and checked first (the wad, the coefficients, the schedule, the
deck); only then is the folder written (:class:`wadsim.rundir.RunDir` lists its files),
so a build that fails on its input leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import layout
from .errors import FileFormatError, FolderInUseError, InputError, PhysicsWarning
from .fileio import atomic_write_text
from .fibres.generate import generate_wad
from .fibres.shape import wad_shape
from .fibres.wad import Wad
from .lammps.datafile import write_data
from .model.beadpairs import near_pairs
from .model.calibration import Coefficients, calibrate, timestep_warning
from .model.hertz import ContactLaw, wall_stiffness
from .protocol.compression import affine_energy_bound, compression_deck, deck_through_frame
from .protocol.onset import Onset, onset_from_frames
from .protocol.parameters import PUNCH_CLEARANCE, Frame, schedule
from .record import BuildRecord, Provenance
from .rundir import LOCK_FILE, RunDir, file_digest
from .scene import Scene, require_scene

#: Throughput on the project's 2-core machine, one MPI rank, whole compression runs: bpm
#: 2.4-2.9 M atom-steps/s at 10k-200k beads (scripts/bench_throughput.py), 3.4-3.8 M at
#: 1.7k beads (scripts/bench_accuracy.py), where angle chains ran 2.6x faster; with the
#: other core idle (beside a second run, 1.8-2.2 M: docs/benchmarks.md). Used only for
#: the time estimate.
ATOM_STEPS_PER_S = {"bpm": 3.0e6, "angle": 7.5e6}
#: Fraction of the hold steps a run takes on average (holds end once the frame settles):
#: 0.41-0.78 over the smoke preset and the nine runs of the README's reduced study.
HOLD_FRACTION = 0.6


@dataclass(frozen=True)
class HoldShares:
    """The share of its cap each kind of hold is expected to take: the reference's (the
    first hold at ρ0), the later frames' and the rest (compaction frames' holds, a relaxed
    reference's rest-shape resets, protocol checks)."""

    reference: float
    later: float
    other: float

    @classmethod
    def uniform(cls, fraction: float) -> "HoldShares":
        return cls(fraction, fraction, fraction)


#: Wave-gated viscous holds (``relaxation = "viscous"``, ``stall_wave_periods`` > 0), as the
#: committed fair runs took them (docs/study_fair/bd, docs/study_fair25,
#: docs/study_attribution/punch; 19 runs): the reference, held over the wad's slowest wave
#: where that wave is longest, 0.48-0.83 of its cap (mean 0.65 over the nine wads and
#: references); a later frame after an affine squeeze 0.076-0.151 (mean 0.12), after a
#: punch's 0.21-0.23 (0.22: a punch moves the wad from one face, which then comes to rest
#: over the slowest wave); the resets of a relaxed reference 0.26-0.40 (0.34; compaction
#: frames' holds, which no committed fair run has, are given that share too). One share for
#: all holds, as before, held for 12-frame runs only, where the later frames outnumber the
#: reference: a run of few frames took twice its estimate.
GATED_HOLD_SHARES = {"affine": HoldShares(0.65, 0.12, 0.34),
                     "punch": HoldShares(0.65, 0.22, 0.34)}
#: Holds with a minimum length (``settle_wave_periods`` > 0), as the committed settling run
#: took them (docs/study_attribution/settling, seed 1: 2 wave periods, tolerances 5×
#: tighter, caps of 130,000 τ, affine): the reference 0.75 of its cap, the later frames
#: 0.53 falling to 0.03 with their periods (0.18 of their caps together). A hold this long
#: is set by the wad's wave period, not by its cap, so the shares hold for caps near that
#: one; the relaxation holds, which no such run has, take the gated share.
SETTLE_HOLD_SHARES = HoldShares(0.75, 0.18, GATED_HOLD_SHARES["affine"].other)
#: LAMMPS memory per bead (bpm/sphere, neighbour lists, wall-contact arrays), measured by
#: scripts/bench_throughput.py: 284 MiB at 50k beads, 1096 MiB at 200k (one rank).
BYTES_PER_BEAD = 5700
#: Overlap [d] of the bead–wall contact whose energy the energy guards allow on top of the
#: wad's initial energy: far below any contact the analysis resolves, far above roundoff.
ENERGY_ALLOWANCE_OVERLAP = 1e-3


def hold_shares(protocol) -> HoldShares:
    """The shares of their caps a run of ``protocol``'s holds are expected to take: by kind
    of hold and drive for wave-gated viscous holds (:data:`GATED_HOLD_SHARES`), the
    shares the settling run measured for holds with a minimum length
    (``settle_wave_periods``, :data:`SETTLE_HOLD_SHARES`), one share for the others
    (:data:`HOLD_FRACTION`)."""
    if protocol.settle_wave_periods > 0:
        return SETTLE_HOLD_SHARES
    gated = protocol.relaxation == "viscous" and protocol.stall_wave_periods > 0
    if not gated:
        return HoldShares.uniform(HOLD_FRACTION)
    return GATED_HOLD_SHARES[protocol.compression_drive]


def expected_steps(frames: list[Frame] | tuple[Frame, ...], total_steps: int,
                   shares: HoldShares | float = HOLD_FRACTION) -> int:
    """Steps a run is expected to take: every ramp, and each hold's share of its steps
    (``shares``, or one fraction for every hold): the reference's, the later frames' and,
    for the rest of ``total_steps`` (the relaxation holds), ``shares.other``."""
    if not isinstance(shares, HoldShares):
        shares = HoldShares.uniform(float(shares))
    ramps = sum(f.ramp_steps for f in frames)
    by_kind = {"reference": shares.reference, "compaction": shares.other}
    frame_holds = sum(f.hold_steps for f in frames)
    expected = ramps + sum(by_kind.get(f.stage, shares.later) * f.hold_steps for f in frames)
    return int(round(expected + shares.other * (total_steps - ramps - frame_holds)))


def initial_energy(wad: Wad, coeffs: Coefficients) -> float:
    """Hertz energy of the wad's contacts before the run [E_f·d³]: bead pairs (the model's
    exclusions, :func:`wadsim.model.beadpairs.near_pairs`) and beads against the lateral
    walls and the bottom punch. A generated wad has none; a hand-made one may."""
    pairs, is_contact = near_pairs(wad.positions, wad.fibre_id, wad.contour,
                                   wad.bead_spacing)
    energy = float(np.sum(ContactLaw.from_coefficients(coeffs)
                          .energy(pairs.distance[is_contact])))
    x, y, z = wad.positions.T
    side = float(wad.box[0])
    wall_gap = np.concatenate([x, side - x, y, side - y, z])
    wall_overlap = np.clip(0.5 - wall_gap, 0.0, None)
    return energy + float(np.sum(0.4 * wall_stiffness(coeffs) * wall_overlap**2.5))


def _warn_about_timestep(coeffs: Coefficients) -> None:
    message = timestep_warning(coeffs)
    if message:
        warnings.warn(message, PhysicsWarning, stacklevel=3)


def _physical_memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(n_beads: float) -> None:
    """Refuse a scene whose run would not fit this machine's memory (estimate: LAMMPS'
    per-bead memory plus the generator's and the analysis', ~1 KB per bead)."""
    need = n_beads * (BYTES_PER_BEAD + 1000) + 200 * 2**20
    have = _physical_memory_bytes()
    if have is not None and need > 0.8 * have:
        raise InputError(f"the scene has ~{n_beads:.3g} beads and needs ~{need / 2**30:.3g} "
                         f"GiB, more than 80 % of this machine's {have / 2**30:.3g} GiB: "
                         "lower total_length or raise bead_spacing (or build on a larger "
                         "machine)")


def check_folder(run_dir: RunDir, force: bool) -> None:
    """Refuse to build into a folder that holds a run or its tables (an archive), unless
    ``force``; refuse always where a live process holds the folder, and ``force`` where
    wadsim did not build the folder (no build record: its files are the user's)."""
    holder = run_dir.held_by_another()
    if holder is not None:
        raise FolderInUseError(f"{run_dir.path} is in use: `{holder.get('command', '?')}` "
                               f"by pid {holder.get('pid', '?')} ({run_dir.path / LOCK_FILE})"
                               ": build into another folder, or wait for it to finish")
    holds = run_dir.has_run() or run_dir.holds_results()
    if not holds:
        return
    what = "the frames of a run" if run_dir.has_run() else \
        "the tables of a run (an archive)"
    if not force:
        raise InputError(f"{run_dir.path} holds {what}: build into another folder, or give "
                         "--force (force=True) to remove that run and build anew")
    if not run_dir.is_built():
        names = ", ".join(p.name for p in layout.owned(run_dir.path)[:3])
        raise InputError(f"{run_dir.path} was not built by wadsim (no "
                         f"{layout.BUILD.name}), yet holds {names}: --force removes only a "
                         "wadsim run's files; build into another folder")


def build(scene: Scene, out: str | os.PathLike, wad: Wad | None = None, *,
          force: bool = False, onset: dict | None = None) -> BuildRecord:
    """Generate the wad (or take ``wad``, e.g. hand-made fibres) and write every input of
    the run into ``out``; returns the build record (also ``out/build.json``). A given wad
    must fit the scene's box side and bead spacing. A folder that holds a run's frames is
    refused unless ``force``, which removes that run first (and nothing else in the folder).
    A scene whose ρ0 follows an onset still to be measured is built by
    :func:`build_scene`, which reads it off the onset scan and passes its record as
    ``onset``.

    Raises
    ------
    InputError, PlacementError
        The scene or the wad cannot make a run, or the folder holds a run; nothing is
        written.
    """
    require_scene(scene)
    run_dir = RunDir(out)
    check_folder(run_dir, force)
    if not scene.resolved:
        raise InputError("reference_over_onset without onset_density: the onset must be "
                         "measured first (`python -m wadsim run` and wadsim.run do, "
                         "`python -m wadsim onset` measures it alone)")
    g = scene.generation
    _check_memory(g.total_length / g.bead_spacing)
    if wad is None:
        wad = generate_wad(g)
    elif not (np.isclose(wad.box[0], g.box_side) and np.isclose(wad.box[1], g.box_side)
              and np.isclose(wad.bead_spacing, g.bead_spacing)):
        raise InputError(f"the wad's box {wad.box[:2].tolist()} and bead spacing "
                         f"{wad.bead_spacing:g} must match box_side {g.box_side:g} and "
                         f"bead_spacing {g.bead_spacing:g}")
    if wad.n_beads == 0:
        raise InputError("the wad has no fibre: raise total_length")
    coeffs = calibrate(g.bead_spacing, scene.resolved_model())
    _warn_about_timestep(coeffs)
    side = float(wad.box[0])
    top_start = float(wad.positions[:, 2].max()) + 0.5 + PUNCH_CLEARANCE
    total_length = wad.total_length
    frames = schedule(total_length, side, top_start, g.reference_density, scene.protocol,
                      coeffs.timestep, g.bead_spacing)
    energy_floor = initial_energy(wad, coeffs) + 0.4 * wall_stiffness(coeffs) * \
        ENERGY_ALLOWANCE_OVERLAP**2.5 + affine_energy_bound(frames, coeffs, wad.n_beads,
                                                           wad.n_fibres)
    deck = compression_deck(scene.protocol, coeffs, side, top_start, total_length, frames,
                            energy_floor=energy_floor)
    reference = next(f.index for f in frames if f.stage == "reference")
    reference_deck = deck_through_frame(deck.text(), reference)
    rate = ATOM_STEPS_PER_S[coeffs.representation]
    expected = expected_steps(frames, deck.total_steps, hold_shares(scene.protocol))
    record = BuildRecord(
        n_fibres=wad.n_fibres, n_beads=wad.n_beads, side=side, top_start=top_start,
        total_length=total_length, reference_density=g.reference_density,
        start_density=total_length / (side * side * top_start), frames=tuple(frames),
        n_records=len(frames) + (scene.protocol.reference == "relaxed"),
        coefficients=coeffs, energy_floor=energy_floor, total_steps=deck.total_steps,
        expected_steps=expected, estimated_wall_s=expected * wad.n_beads / rate,
        max_wall_s=deck.total_steps * wad.n_beads / rate,
        estimated_memory_mib=wad.n_beads * BYTES_PER_BEAD / 2**20 + 50,
        shape=wad_shape(wad, g.persistence_length), provenance=Provenance.collect(),
        inputs_digest={}, onset=onset if onset is not None else
        {"density": g.onset_density, "source": "given"} if g.onset_density else None,
        reference_deck_digest=hashlib.sha256(reference_deck.encode()).hexdigest())
    written = [run_dir.path, run_dir.frames_dir, run_dir.wad_file, run_dir.data,
               run_dir.deck, run_dir.scene_file, run_dir.record_file]
    existed = {path: path.exists() for path in written}
    if force:
        run_dir.clear()
    run_dir.create()
    try:
        wad.save(run_dir.wad_file)
        write_wad_data(run_dir.data, wad, coeffs, top_start, scene.model.allow_inexact)
        record = run_dir.write_build(scene, record, deck.text())
    except BaseException:
        # Leave the folder as it was: remove what this build created, newest first.
        for path in reversed(written):
            if existed[path]:
                continue
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        raise
    return record


@dataclass(frozen=True)
class OnsetPending:
    """A build waiting for its onset (``reference_over_onset`` without ``onset_density``):
    the onset scan of the very wad the run will compress is built in ``out/onset`` (its
    build record: ``scan``), and ``out/scene.toml`` holds the scene as given. Nothing has
    run: ``python -m wadsim run -o OUT`` (:func:`wadsim.run`) runs the scan, then builds
    and runs the compression; by hand, ``cd OUT/onset && lmp -in in.wad``, then ``build``
    again builds the compression from the onset read off the scan."""

    out: Path
    scan: BuildRecord

    @property
    def scan_dir(self) -> Path:
        return self.out / layout.ONSET_DIR.name

    def summary(self) -> str:
        return (f"rho0 follows the load-bearing onset, not measured yet: built its scan in "
                f"{self.scan_dir} ({self.scan.summary()})")


def scan_onset_of(scan_dir: RunDir) -> Onset | None:
    """The onset read off a complete onset scan's frames (None: its densest frame bears no
    load), written to the scan's :data:`~wadsim.layout.ONSET_RESULT` as the stage's
    artefact. Analysis only: nothing runs."""
    scan_dir.require_complete()
    record = scan_dir.record()
    onset = onset_from_frames(scan_dir.frames(), record.total_length / record.n_fibres)
    found = None if onset is None else \
        {k: None if isinstance(v, float) and math.isnan(v) else v
         for k, v in onset.to_dict().items()}
    atomic_write_text(scan_dir.table(layout.ONSET_RESULT.name),
                      json.dumps({"onset": found}, indent=1) + "\n")
    return onset


def build_scene(scene: Scene, out: str | os.PathLike, wad: Wad | None = None, *,
                force: bool = False) -> BuildRecord | OnsetPending:
    """:func:`build`, also for a scene whose ρ0 follows an onset it does not give, in two
    stages, neither of which runs LAMMPS: first the onset scan of the very wad the run
    will compress, in ``out/onset`` (returned as :class:`OnsetPending`); once that scan has
    run, the compression, with ρ0 from the onset read off its frames (:func:`scan_onset_of`),
    which build.json records."""
    require_scene(scene)
    if scene.resolved:
        return build(scene, out, wad, force=force)
    run_dir = RunDir(out)
    check_folder(run_dir, force)
    if force:
        run_dir.clear()
    scan_dir, scan = RunDir(run_dir.onset_dir), scene.onset_scan()
    if scan_dir.is_built() and scan_dir.scene() != scan:
        raise InputError(f"{scan_dir.path} holds the onset scan of another scene: build "
                         "into another folder, or give --force (force=True) to start over")
    if not (scan_dir.is_built() and scan_dir.is_complete()):
        record = scan_dir.record() if scan_dir.is_built() else \
            build(scan, scan_dir.path, wad)
        atomic_write_text(run_dir.scene_file, scene.to_toml())
        return OnsetPending(run_dir.path, record)
    onset = scan_onset_of(scan_dir)
    if onset is None:
        raise InputError(f"the wad carries no load up to the onset scan's densest frame "
                         f"(see {scan_dir.path / layout.FRAMES_TABLE.name}), so "
                         "reference_over_onset has no onset to multiply: give "
                         "reference_density, or a wad with more contacts per fibre (longer "
                         "fibres, a denser start)")
    if math.isnan(onset.lower):
        warnings.warn(f"the wad carries load from the onset scan's first frame, rho·d² "
                      f"{onset.density:.4g}: its onset lies at or below it, and rho0 is set "
                      "from that bound (generate the wad looser, a lower "
                      "generation_density, to measure it)", PhysicsWarning, stacklevel=2)
    return build(scene.with_onset(onset.density), out, scan_dir.wad(),
                 onset={**onset.to_dict(), "source": "scan of this wad",
                        "scan": run_dir.onset_dir.name,
                        "lower": None if math.isnan(onset.lower) else onset.lower})


def pending_scene(run_dir: RunDir) -> Scene | None:
    """The scene a folder's build waits to build once its onset scan has run (see
    :class:`OnsetPending`), or None if it waits for nothing."""
    if run_dir.is_built() or not run_dir.scene_file.is_file() or \
            not RunDir(run_dir.onset_dir).is_built():
        return None
    return run_dir.scene()


def resume_deck(run_dir: RunDir, after: int) -> tuple[str, int]:
    """The text and steps of the deck that continues the run in ``run_dir`` from frame
    ``after``'s checkpoint: the protocol from the run's scene, the model from its build
    record (the coefficients the run started with), the punch work so far from its frames."""
    record = run_dir.record()
    deck = compression_deck(run_dir.scene().protocol, record.coefficients, record.side,
                            record.top_start, record.total_length, list(record.frames),
                            energy_floor=record.energy_floor, resume_after=after,
                            work_before=run_dir.work_until(after))
    return deck.text(), deck.total_steps


def write_wad_data(path: str | os.PathLike, wad: Wad, coeffs: Coefficients, top_start: float,
                   allow_inexact: bool) -> None:
    """The LAMMPS data file of a build: the box from the origin (MDAnalysis shifts dump
    coordinates by its origin) to 1 d above the top punch's start."""
    side = float(wad.box[0])
    write_data(path, wad, coeffs, box_lo=[0.0, 0.0, 0.0], box_hi=[side, side, top_start + 1.0],
               allow_inexact=allow_inexact)


def built_wad(run_dir: RunDir) -> Wad:
    """The wad ``run_dir`` was built from: its wad.npz, or, for an archive (which keeps
    scene.toml and build.json only), the wad generated again from the scene, checked
    against the SHA-256 of the data file the run was built from (generation is
    deterministic in its seed, but another wadsim version may generate another wad)."""
    if run_dir.wad_file.is_file():
        return run_dir.wad()
    scene, record = run_dir.scene(), run_dir.record()
    expected = record.inputs_digest.get(run_dir.data.name)
    if expected is None:
        raise FileFormatError(f"{run_dir.record_file} records no digest of "
                              f"{run_dir.data.name}: the wad cannot be checked")
    wad = generate_wad(scene.generation)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / run_dir.data.name
        write_wad_data(data, wad, record.coefficients, record.top_start,
                       scene.model.allow_inexact)
        if file_digest(data) != expected:
            raise FileFormatError(f"the wad generated again from {run_dir.scene_file} is not "
                                  f"the one {run_dir.path} was built from (its data file "
                                  "digest differs: another generator version?)")
    return wad
