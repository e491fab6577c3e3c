"""The fibre model against beam theory and Hertz contact (small LAMMPS scenes).

Tolerances are the issue's: beam scenes 3 %, Hertz 10 %, buckling 5 %, energy drift 0.1 %.
Where they come from is in each scene's docstring (``wadsim.verify``): damped dynamics
relaxes the slowest mode by e^-25, so the residual error is the model's, not the solver's.
"""

from __future__ import annotations

import numpy as np
import pytest

from wadsim.model.calibration import Coefficients, ModelParameters, calibrate
from wadsim.verify import scenes as verify

pytestmark = pytest.mark.lammps

BPM = {b: calibrate(b) for b in (0.5, 1.0)}
ANGLE = {b: calibrate(b, ModelParameters(representation="angle", allow_inexact=True))
         for b in (0.5, 1.0)}


def _assert_all_pass(checks):
    assert checks, "scene returned no checks"
    for c in checks:
        if c.expected == "info":
            continue
        assert "NOT CONVERGED" not in c.note, c
        assert c.passed, f"{c.scene} / {c.quantity}: theory {c.theory:.6g}, measured " \
                         f"{c.measured:.6g} (ratio {c.ratio:.4f}, tolerance {c.tolerance})"


FAST = ["cantilever", "three_point_straight", "crossed_fibres", "fibre_on_wall", "friction"]
SLOW = ["three_point_crimped", "euler_buckling", "stable_timestep"]


@pytest.mark.parametrize("scene", FAST)
def test_fast_scenes_half_diameter_spacing(scene, tmp_path):
    _assert_all_pass(verify.SCENES[scene](BPM[0.5], tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("b", [0.5, 1.0])
@pytest.mark.parametrize("scene", SLOW)
def test_slow_scenes(scene, b, tmp_path):
    _assert_all_pass(verify.SCENES[scene](BPM[b], tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("scene", FAST)
def test_fast_scenes_full_diameter_spacing(scene, tmp_path):
    _assert_all_pass(verify.SCENES[scene](BPM[1.0], tmp_path))


@pytest.mark.slow
def test_crimped_extension_bpm_at_full_diameter(tmp_path):
    checks = verify.crimp_extension(BPM[1.0], tmp_path)
    _assert_all_pass(checks)
    model, sampling = checks
    # The beads' chords cut the sine's crests, so the polyline the chain is has less crimp
    # and is stiffer in extension than the sine it samples; at 10 beads per wavelength the
    # frames differ by ~4 %, which is why that row is information, not a model check.
    assert sampling.expected == "info"
    assert sampling.theory > model.theory


@pytest.mark.slow
def test_angle_model_has_the_crimp_zero_mode_and_bpm_does_not(tmp_path):
    angle, _ = verify.crimp_extension(ANGLE[0.5], tmp_path / "angle")
    bpm, _ = verify.crimp_extension(BPM[0.5], tmp_path / "bpm")
    assert angle.expected == "fail" and not angle.passed
    # Same fibre, same load: angle potentials let the crimp unbend by rotating about the
    # bonds, so the compliance is many times the beam's; bpm stays within 3 % of it.
    assert angle.ratio > 10
    assert abs(bpm.ratio - 1) < verify.BEAM_TOLERANCE


@pytest.mark.parametrize("b", [0.5, 1.0])
def test_energy_is_conserved_without_damping(b, tmp_path):
    _assert_all_pass(verify.energy_conservation(ANGLE[b], tmp_path))


def test_the_contact_dump_holds_the_whole_frictional_force(tmp_path):
    # Two crossed fibres, the top one dragged along the bottom one until it slides: the
    # contact dump's normal and tangential columns (as the compression deck writes them),
    # summed over the top fibre's contacts, must be the force LAMMPS applies to the top
    # fibre (bonds inside a fibre cancel in the sum). A sign or column slip in either
    # part, or a tangential part left out, breaks it.
    from wadsim.lammps.dumps import read_pairs_dump
    from wadsim.protocol import compression

    coeffs = Coefficients(**{**BPM[0.5].to_dict(), "friction": 0.4})
    m = 2 * int(round(3.0 / 0.5)) + 1
    bottom = verify._straight(m, 0.5) - [(m // 2) * 0.5, 0, 0]
    top = verify._straight(m, 0.5)[:, [1, 0, 2]] - [0, (m // 2) * 0.5, 0] + [0, 0, 0.98]
    dump = [ln for ln in compression.record_lines(0, 2, friction=True)
            if ln.startswith("write_dump all local")][0].replace(
        f"{compression.FRAMES_DIR}/contacts.0000.dump", "contacts.dump")
    thermo = verify._run(tmp_path, "drag", [bottom, top], coeffs, [
        f"group mover id {m + 1}:{2 * m}",
        "fix drive mover move linear 1e-4 0 0",
        *compression.snapshot_lines(header=False, friction=True),
        "compute top_f mover reduce sum fx fy fz",
        "run 2000", dump,
    ], {"fx": "c_top_f[1]", "fz": "c_top_f[3]"}, 0, integrate=None, thermo_every=1)
    pairs = read_pairs_dump(tmp_path / "drag" / "contacts.dump")
    contact = pairs.distance < 1.0
    assert contact.sum() >= 1
    # pairs come back with i < j: the bottom fibre's bead first, force on it; the top
    # fibre feels the opposite.
    on_top = -(pairs.force[contact] + pairs.tangential[contact]).sum(axis=0)
    total = np.array([thermo["fx"].iloc[-1], thermo["fz"].iloc[-1]])
    assert abs(on_top[0]) > 0.1 * abs(on_top[2])       # it slides: a real tangential part
    np.testing.assert_allclose(on_top[[0, 2]], total, rtol=1e-9, atol=1e-15)
