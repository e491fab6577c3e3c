import sys

import wadsim

if getattr(wadsim, "__file__", None) is None:
    # A folder named wadsim without __init__.py (a clone, from its parent folder) came
    # first on sys.path: Python made it a namespace package, and the editable install's
    # submodules load without the package's own __init__.
    print(f"wadsim: error: the folder {list(wadsim.__path__)[0]} shadows the installed "
          "wadsim package; run from another folder (e.g. inside the clone)", file=sys.stderr)
    sys.exit(2)

from .cli import main  # noqa: E402 (only once the package is the real one)

sys.exit(main())
