"""Model coefficients and LAMMPS data files (data files are read back by LAMMPS and
MDAnalysis)."""

from __future__ import annotations

import math

import MDAnalysis as mda
import numpy as np
import pytest

from wadsim.lammps import deck as deckmod
from wadsim.lammps.datafile import MDANALYSIS_ATOM_STYLE, is_crimped, write_data
from wadsim.errors import InputError
from wadsim.fibres.generate import generate_wad
from wadsim.fibres.geometry import sine_crimp
from wadsim.model.calibration import ModelParameters, calibrate
from wadsim.model.hertz import (crossed_fibre_force, effective_modulus, hertz_force,
                                mindlin_stiffness)
from wadsim.lammps.runner import run_deck
from wadsim.fibres.wad import Wad


def test_bead_mass_is_fibre_mass_per_length_not_sphere_volume():
    c = calibrate(0.5)
    assert c.bead_mass == pytest.approx(math.pi / 4 * 0.5, rel=1e-15)
    # The data file gives LAMMPS a density; LAMMPS multiplies it by the sphere volume.
    assert c.bead_density * math.pi / 6 == pytest.approx(c.bead_mass, rel=1e-15)


def test_bead_pair_modulus_reproduces_crossed_cylinder_hertz():
    # Two beads (R_eff = d/4) with the pair modulus must give the crossed-fibre law (R = d/2).
    c = calibrate(0.5)
    for delta in (1e-4, 1e-2, 0.1):
        bead_pair = hertz_force(delta, 0.25, c.contact_modulus, c.poisson_ratio)
        assert bead_pair == pytest.approx(crossed_fibre_force(delta, 0.3), rel=1e-14)
    assert effective_modulus(1.0, 0.3) == pytest.approx(1 / (2 * 0.91))


def test_bead_pair_mindlin_stiffness_is_the_crossed_fibres():
    # The √2 of the pair modulus scales G* by √2 and a = √(R·δ) is √2 smaller for R = d/4
    # than for the crossed fibres' R = d/2: the two cancel in k_t = 8·G*·a.
    c = calibrate(0.5)
    for delta in (1e-4, 1e-2):
        assert mindlin_stiffness(delta, 0.25, c.contact_modulus, c.poisson_ratio) == \
            pytest.approx(mindlin_stiffness(delta, 0.5, 1.0, c.poisson_ratio), rel=1e-14)
    # Mindlin (1949) for one material: G* = E/(4(2−ν)(1+ν)) (the LAMMPS pair granular
    # documentation's G_eff), a = √(R·δ) = √(0.5·0.01): 8·a/(4·1.7·1.3).
    assert mindlin_stiffness(0.01, 0.5, 1.0, 0.3) == \
        pytest.approx(8 * math.sqrt(0.005) / (4 * 1.7 * 1.3), rel=1e-14)


def test_frictionless_contacts_keep_no_history_and_friction_adds_mindlin():
    plain = "\n".join(deckmod.model_lines(calibrate(0.5), "wad.data"))
    assert "tangential linear_nohistory 0 0" in plain and "mindlin" not in plain
    assert "mindlin" not in deckmod.wall_contact(calibrate(0.5))
    rough = calibrate(0.5, ModelParameters(friction=0.3, wall_friction=0.2))
    assert "tangential mindlin NULL 0 0.29999999999999999" in \
        "\n".join(deckmod.model_lines(rough, "wad.data"))
    assert deckmod.wall_contact(rough).endswith("tangential mindlin NULL 0 0.20000000000000001")


def test_timestep_rule_and_override():
    assert calibrate(0.5).timestep == pytest.approx(0.05)
    assert calibrate(1.0, ModelParameters(timestep=0.02)).timestep == 0.02
    # Friction halves the default (a measured margin, FRICTION_TIMESTEP_FACTOR), not a
    # timestep the scene gives.
    assert calibrate(0.5, ModelParameters(wall_friction=0.1)).timestep == pytest.approx(0.025)
    assert calibrate(0.5, ModelParameters(friction=0.1, timestep=0.04)).timestep == 0.04


@pytest.mark.parametrize("kwargs, match", [
    ({"representation": "spring"}, "representation must be one of"),
    ({"poisson_ratio": 0.6}, r"poisson_ratio must be in \[0, 0.499\]"),
    ({"axial_stiffness_scale": 0}, r"axial_stiffness_scale must be in \(0, 1\]"),
    ({"timestep": 2}, r"timestep must be in \(0, 1\]"),
    ({"allow_inexact": "yes"}, "allow_inexact must be true or false"),
    ({"friction": -0.1}, r"friction must be in \[0, 10\]"),
    ({"wall_friction": 11}, r"wall_friction must be in \[0, 10\]"),
])
def test_bad_model_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        ModelParameters(**kwargs)


def test_bead_spacing_outside_the_exclusion_range_is_refused():
    with pytest.raises(InputError, match=r"bead_spacing must be in \[0.3, 1\] d"):
        calibrate(0.25)


def _two_fibres():
    straight = np.column_stack([np.arange(21) * 0.5, np.zeros(21), np.zeros(21)])
    crimped = sine_crimp(30, 0.5, 0.5, 10.0) + [0, 3, 0]
    return straight, crimped


def test_angle_representation_refuses_crimp_unless_asked(tmp_path):
    straight, crimped = _two_fibres()
    wad = Wad.from_fibres([straight, crimped], box=[20, 10, 5], bead_spacing=0.5)
    assert is_crimped(wad)
    angle = calibrate(0.5, ModelParameters(representation="angle"))
    with pytest.raises(InputError, match="cannot hold crimp.*use 'bpm'"):
        write_data(tmp_path / "w.data", wad, angle, box_lo=[-1, -1, -1], box_hi=[20, 10, 5])
    write_data(tmp_path / "w.data", wad, angle, box_lo=[-1, -1, -1], box_hi=[20, 10, 5],
               allow_inexact=True)
    only_straight = Wad.from_fibres([straight], box=[20, 10, 5], bead_spacing=0.5)
    assert not is_crimped(only_straight)
    path = write_data(tmp_path / "s.data", only_straight, angle, box_lo=[-1, -1, -1],
                      box_hi=[20, 10, 5])
    assert "1 angle types" in path.read_text()


def test_from_fibres_checks_bond_lengths():
    with pytest.raises(InputError, match="bond lengths"):
        Wad.from_fibres([np.array([[0, 0, 0], [0.6, 0, 0.0]])], box=[5, 5, 5], bead_spacing=0.5)


@pytest.mark.lammps
@pytest.mark.parametrize("representation", ["bpm", "angle"])
def test_data_file_roundtrips_through_lammps_and_mdanalysis(tmp_path, representation):
    wad = generate_wad(persistence_length=10, total_length=300, seed=4)
    coeffs = calibrate(0.5, ModelParameters(representation=representation,
                                            allow_inexact=True))
    write_data(tmp_path / "wad.data", wad, coeffs, box_lo=[0, 0, 0], box_hi=wad.box,
               allow_inexact=True)
    deck = deckmod.Deck("roundtrip").add("model", deckmod.model_lines(coeffs, "wad.data"))
    deck.add("output", deckmod.thermo_lines(1)).run(0)
    deck.add("write", ["write_data back.data nocoeff"])
    run_deck(deck, tmp_path, backend="python", quiet=True)

    style = MDANALYSIS_ATOM_STYLE[representation]
    ours = mda.Universe(str(tmp_path / "wad.data"), atom_style=style)
    back = mda.Universe(str(tmp_path / "back.data"), atom_style=style)
    # Fibres are MDAnalysis fragments, in order, with the wad's beads.
    assert len(ours.atoms.fragments) == wad.n_fibres
    lengths = [len(f) for f in sorted(ours.atoms.fragments, key=lambda f: f.indices[0])]
    assert lengths == list(np.diff(wad.fibre_offsets()))
    # MDAnalysis stores float32 positions: compare at that precision.
    np.testing.assert_allclose(ours.atoms.positions, wad.positions, atol=1e-4)
    # LAMMPS read the same atoms, bonds and molecules back (write_data sorts by ID).
    order = np.argsort(back.atoms.ids)
    np.testing.assert_array_equal(back.atoms.ids[order], ours.atoms.ids)
    np.testing.assert_allclose(back.atoms.positions[order], ours.atoms.positions, atol=1e-5)
    assert len(back.bonds) == len(ours.bonds) == wad.n_beads - wad.n_fibres
    np.testing.assert_array_equal(back.atoms.resids[order], wad.fibre_id + 1)


def test_a_frictionless_scene_adds_no_friction_command(tmp_path):
    # μ = μ_wall = 0 must be the frictionless deck of before friction existed: no contact
    # history, no wall output, no tangential columns, no walls' share in the settle test.
    from wadsim.builder import build
    from wadsim.scene import Scene

    build(Scene.preset("smoke"), tmp_path / "plain")
    build(Scene.preset("smoke").with_settings(["friction=0.2", "wall_friction=0.1"]),
          tmp_path / "rough")
    plain = (tmp_path / "plain" / "in.wad").read_text()
    rough = (tmp_path / "rough" / "in.wad").read_text()
    for marker in ("mindlin", " p1 p2 p3", "s_walls", "ftx_over_Efd2", "wadsim_walls_fz"):
        assert marker not in plain
        assert marker in rough
    assert "xplane 0 20.0 contacts" not in plain and "xplane 0 20.0 contacts" in rough


def test_bond_damping_coefficients_follow_the_calibration():
    # Off by default (the deck of before bond_damping), refused outside its range and for
    # the angle representation, and each constant linear in zeta.
    assert calibrate(0.5).bond_gn == calibrate(0.5).bond_gt == 0.0
    with pytest.raises(InputError, match=r"bond_damping must be in \[0, 0.2\]"):
        ModelParameters(bond_damping=0.3)
    with pytest.raises(InputError, match="bond_damping needs representation = 'bpm'"):
        ModelParameters(representation="angle", bond_damping=0.05)
    one, two = (calibrate(0.5, ModelParameters(bond_damping=z)) for z in (0.05, 0.1))
    for name in ("bond_gn", "bond_gs", "bond_gr", "bond_gt"):
        assert getattr(two, name) == pytest.approx(2 * getattr(one, name), rel=1e-12)


def _damping_ratio(t: np.ndarray, signal: np.ndarray) -> tuple[float, float]:
    """Damping ratio and natural frequency of a free damped oscillation, fitted by scipy
    (no formula of the calibration involved); the start guess of the frequency from the
    signal's zero crossings."""
    from scipy.optimize import curve_fit

    def model(t, a, zeta, omega, phase):
        return a * np.exp(-zeta * omega * t) * np.cos(omega * np.sqrt(1 - zeta**2) * t + phase)

    crossings = t[1:][np.diff(np.sign(signal)) != 0]
    omega = np.pi / np.mean(np.diff(crossings))
    params, _ = curve_fit(model, t, signal, p0=(signal[0], 0.1, omega, 0.0),
                          bounds=([-np.inf, 0.0, 0.5 * omega, -np.pi],
                                  [np.inf, 0.9, 2.0 * omega, np.pi]))
    return float(params[1]), float(params[2])


@pytest.mark.lammps
@pytest.mark.parametrize("mode", ["stretch", "twist"])
def test_a_damped_bond_rings_down_at_its_damping_ratio(tmp_path, mode):
    """Two beads joined by one bpm bond, set oscillating against each other (along the
    bond, or spinning oppositely about it), ring down with the damping ratio the scene
    asked for, at the frequency of the spring and the reduced mass (or inertia).

    Tolerance 5 %: at ω·dt ≈ 0.57 (stretch, b = 1, dt = 0.4) the discrete integration
    shifts the frequency by (ω·dt)²/24 ≈ 1.3 % in theory; measured 2.9 % (stretch) and
    1.7 % (twist), with ζ within 0.4 %. A factor 2 wrong in a constant (the ½ of the
    torques, the reduced mass) moves ζ by 30-100 %."""
    from wadsim.verify.scenes import _run, _straight

    zeta = 0.05
    coeffs = calibrate(1.0, ModelParameters(bond_damping=zeta, timestep_fraction=0.4))
    mass, inertia = coeffs.bead_mass, 0.1 * coeffs.bead_mass
    if mode == "stretch":
        omega = math.sqrt(coeffs.bond_kr / (mass / 2))
        kick = ["velocity all set 0 0 0", "set atom 1 vx 1e-4", "set atom 2 vx -1e-4"]
        column = {"signal": "v_vx1"}
        kick.append("variable vx1 equal vx[1]")
    else:
        omega = math.sqrt(coeffs.bond_kt / (inertia / 2))
        kick = ["velocity all set 0 0 0", "set atom 1 omega 1e-4 0 0",
                "set atom 2 omega -1e-4 0 0", "group first id 1",
                "compute wadsim_spin first property/atom omegax",
                "compute wadsim_spin1 first reduce sum c_wadsim_spin"]
        column = {"signal": "c_wadsim_spin1"}
    steps = int(15 * 2 * math.pi / (omega * coeffs.timestep))
    thermo = _run(tmp_path, mode, [_straight(2, 1.0)], coeffs, kick, column, steps,
                  thermo_every=1)
    t = thermo["step"].to_numpy() * coeffs.timestep
    measured_zeta, measured_omega = _damping_ratio(t, thermo["signal"].to_numpy())
    assert measured_omega == pytest.approx(omega, rel=0.05)
    assert measured_zeta == pytest.approx(zeta, rel=0.05)
