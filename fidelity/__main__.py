"""`python -m fidelity`: the `fidelity` console script, for environments where only the interpreter is
on PATH."""

import sys

from fidelity.cli import main

sys.exit(main())
