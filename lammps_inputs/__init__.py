"""LAMMPS input-deck templates (``*.in``), filled by :mod:`wadsim.deck`.

Placeholders are ``@name@`` (LAMMPS owns ``$`` and braces). Each template is one block of
a deck; ``wadsim.deck`` assembles the blocks a scene needs.
"""
