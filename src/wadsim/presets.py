"""The built-in scenes, as plain data: each preset is only what differs from the defaults.

Kept apart from :mod:`wadsim.scene`, which validates them, so that the command line can
name them in its help without importing the scene machinery (and pandas with it).
"""

from __future__ import annotations

#: Presets: only what differs from the defaults. ``paper`` uses L_p = 50 d, for which the
#: paper's proportions give a wad at ρ0 = 2.93e-3 d⁻² of height 1.6 L (H0/L = 12/(ρ0 L_p²)):
#: long enough for 1500 L_p of fibre to be representative, small enough (150,000 beads at
#: b = d/2) to run on a workstation.
PRESETS: dict[str, dict] = {
    # A mat rather than a wad: at 67x the paper's density (contacts every ~3 d) a box of
    # 2 L_p side with 800 d of fibre is a connected network, small enough to build, run and
    # analyse in minutes. rho0 is 1.5x the load-bearing onset measured on this wad
    # (`python -m wadsim onset --preset smoke --seeds 0 1 2 3 4`, docs/onset.md: onsets
    # 0.078-0.131, mean 0.104; 0.131 is where every seed carries load), so that the
    # reference is a loaded network; three compaction frames below it, held as long as the
    # scan holds its frames, show the onset in the run's own transmission curve. Holds of
    # up to 60,000 steps let the frames after onset settle; before rho0 the bottom punch
    # feels little, so 10,000 suffice. Near the onset no relaxation settles a frame within
    # its hold and the methods end at S many times apart (docs/relaxation.md): the
    # protocol check holds every frame from rho0 on again with the other relaxation, so
    # that each carries that uncertainty.
    "smoke": dict(persistence_length=10.0, box_side=20.0, total_length=800.0,
                  bead_spacing=1.0, generation_density=0.05, reference_over_onset=1.5,
                  onset_density=0.1308, compaction_ratio=2.0, n_frames=6,
                  n_compaction_frames=3, punch_speed=0.003, relax_steps=60000,
                  compaction_relax_steps=10000, relax_iterations=2, thermo_every=500,
                  protocol_check=True),
    # small and paper follow the accuracy benchmark (README, docs/bench/): b = d/2, bpm, full
    # axial stiffness, Cundall damping 0.5, settle tolerance 2 %, dt = 0.4·b (mean S error
    # 1.2 % / 1.9 % on the small / large woodpile, floors 3.4 % / 2.0 %; 3x faster; the
    # largest timestep measured, 1.25x below the 0.5·b stability limit of free chains, and
    # no wad run there blew up) and punch speed 0.01 (4.4 % / 3.4 %; 1.5x on wads; 0.02 is
    # unmeasured). They squeeze affinely (compaction_drive and compression_drive): their
    # boxes are 5 L_p wide, where a punch sweeps a loose frictionless wad into a layer
    # ahead of it (docs/onset.md), and on the README's study A the affine squeeze settled
    # 9 of 12 frames from rho0 where the punch at the same dt settled 7, at 0.48-0.67 of
    # its steps per settled frame (two seeds, docs/relaxation.md). The bead spacing is the
    # one knob with a systematic error: loaded crossings of bead chains sink
    # 1 - sqrt(1 - b²/2) d into each other's grooves, which shifts S(ρ) along ρ (woodpile:
    # 3-4 % in ρ between b = d/3 and d/2, 5 % for 2d/3, 16-21 % for d). d/3, the finest
    # allowed, costs 2x d/2 and still leaves 2.8 % of d.
    # Holds of up to 6000 time units (30,000 steps at dt = 0.2), given in time so that a
    # study of b or dt keeps them; near the onset of load transmission even these do not
    # settle, and frames say so.
    "small": dict(persistence_length=20.0, total_length=6000.0, bead_spacing=0.5,
                  compaction_ratio=10.0, n_frames=16, punch_speed=0.01, relax_time=6000.0,
                  timestep_fraction=0.4, compaction_drive="affine",
                  compression_drive="affine"),
    # The fair study's scene (docs/results.md): small's box (L = 5 L_p = 100 d) with 5x
    # its fibre (30,000 d) at b = d, rho0 at 1.5x the load-bearing onset measured on it
    # (0.0262, the affine onset of seed 1), compressed to 5 rho0. Holds from rho0 on are
    # viscous and may stall only after one period of the wad's slowest wave (23,000 tau
    # at rho0), under a cap above it; the ramps are Cundall
    # (viscous ramps blew up at dt 0.4 b), and bond damping keeps the chains' zig-zag from
    # growing in the weakly damped holds (it blew a hold up at 4.2 rho0 without):
    # docs/relaxation.md (v), (vi).
    "fair": dict(persistence_length=20.0, total_length=30000.0, bead_spacing=1.0,
                 generation_density=0.02, n_compaction_frames=0, reference_over_onset=1.5,
                 onset_density=0.0261625565300598, compaction_ratio=5.0, n_frames=10,
                 punch_speed=0.01, relax_time=30000.0, timestep_fraction=0.4,
                 compaction_drive="affine", compression_drive="affine",
                 relaxation="viscous", ramp_relaxation="cundall", stall_wave_periods=1.0,
                 bond_damping=0.05),
    # The paper's stated numbers: its build says that at its rho0 the fibres of this L_p
    # have ~1 contact each, too few to carry load (docs/onset.md).
    "paper": dict(persistence_length=50.0, bead_spacing=0.5, compaction_ratio=10.0,
                  n_frames=24, punch_speed=0.01, relax_time=6000.0, timestep_fraction=0.4,
                  compaction_drive="affine", compression_drive="affine"),
    # The smallest change that gives the paper's wad a loaded reference: rho0 at 1.5x its
    # measured onset (expected at 0.005-0.013, from the onsets measured in contacts per
    # fibre: rho0 2.5-7x the paper's), generated below that. Measure the onset first
    # (`python scripts/reproduce_paper.py --preset paper_loaded --onset-only`: hours here)
    # and give it as onset_density, or run measures it on each wad. Its holds are still
    # Cundall's, which near the onset do not settle a wad (docs/relaxation.md); the fair
    # preset's holds run at b = d/2 too (relaxation.md (viii)), but need a cap above the
    # wave period at rho0, unmeasured at this L_p: take it from a first run.
    "paper_loaded": dict(persistence_length=50.0, bead_spacing=0.5, compaction_ratio=8.0,
                         generation_density=0.004, reference_over_onset=1.5, n_frames=24,
                         punch_speed=0.01, relax_time=6000.0, timestep_fraction=0.4,
                         compaction_drive="affine", compression_drive="affine",
                         protocol_check=True),
}
