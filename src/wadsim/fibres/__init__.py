"""The fibres: worm-like chain statistics, the wad generator and the wad container.

- :mod:`.parameters` — :class:`GenerationParameters`, validated (paper, section 2).
- :mod:`.wlc` — the bending law of a discrete worm-like chain and its measurements.
- :mod:`.generate` — :func:`generate_wad`, fibres grown between the lateral walls.
- :mod:`.wad` — :class:`Wad`, bead positions, contour positions, box; ``.npz`` storage.
- :mod:`.geometry` — pure geometry: beads on a polyline, crimped and woodpile fibres.
"""
