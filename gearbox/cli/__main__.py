"""``python -m gearbox.cli``: the same as the ``gearbox`` command."""
import sys

from .main import main

sys.exit(main())
