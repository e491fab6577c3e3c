"""LAMMPS: the deck writer, data files, the runners and the readers of what LAMMPS wrote.

- :mod:`.env` — loads the LAMMPS Python module with its MPI library (no LD_LIBRARY_PATH).
- :mod:`.deck` — :class:`~.deck.Deck` and the generic blocks (model, thermo, guards).
- :mod:`.datafile` — data files of a wad.
- :mod:`.runner` — runs a deck in a folder, in a child process, and never hides a failure.
- :mod:`.thermo`, :mod:`.dumps` — the thermo table and the snapshots, full precision.
- :mod:`.doctor` — ``wadsim info``: versions and the styles wadsim needs.
"""
