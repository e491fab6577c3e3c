"""The fibre model: bead-chain coefficients, the contact law, and the beam theory that
checks them (the LAMMPS runs that do are in :mod:`wadsim.verify`).

- :mod:`.calibration` — :class:`ModelParameters` and :func:`calibrate`: every LAMMPS
  coefficient from E_f·A and E_f·I.
- :mod:`.hertz` — the Hertz law of bead pairs and walls, in one place.
- :mod:`.beadpairs` — which bead pairs the model lets touch, and which are near.
- :mod:`.beamtheory` — an independent Euler–Bernoulli frame solver.
"""
