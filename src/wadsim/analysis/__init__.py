"""The analysis of a run: bead contacts → fibre crossings → load-bearing network →
segments, l_c and S per frame; and the scaling fits the study draws on.

- :mod:`.contacts` — crossings merged from bead contacts; which carry load.
- :mod:`.segments` — segments between contacts, l_c, the exponential test.
- :mod:`.loadbearing` — :class:`LoadBearingContacts` (an MDAnalysis analysis),
  :func:`open_run`, :func:`run_results` and :func:`analyze` (one path: the API's numbers
  are the CLI's).
- :mod:`.scaling` — realizations combined, local slopes, regimes, power-law and S fits.
"""

from .loadbearing import (DEFAULT_FLOOR_FRACTION, DEFAULT_THRESHOLD, RESULT_COLUMNS,
                          SENSITIVITY_THRESHOLDS, LoadBearingContacts, analyze, open_run,
                          results_table, run_results)

__all__ = ["LoadBearingContacts", "open_run", "analyze", "results_table", "run_results",
           "RESULT_COLUMNS", "DEFAULT_THRESHOLD", "DEFAULT_FLOOR_FRACTION", "SENSITIVITY_THRESHOLDS"]
