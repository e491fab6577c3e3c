"""The compression protocol: parameters, frame schedule, the deck's frame blocks and what
the frames table says about quasi-staticity.

- :mod:`.parameters` — :class:`ProtocolParameters`, :class:`Frame`, :func:`schedule`.
- :mod:`.compression` — the compression deck: punches, holds that settle, records,
  checkpoints, the relaxed reference, the resumed deck.
- :mod:`.frames` — the frames table, load transmission, the physics warnings.
"""
