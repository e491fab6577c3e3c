"""The paper's study from run folders: cases of realizations, fits, figures, the report.

- :mod:`.report` — :func:`~.report.report`: cases, fits.csv, curves.csv, runs.csv,
  Figs. 2 and 4.
- :mod:`.plotting` — the plots (one function per figure, ``ax=None`` makes one).
"""
