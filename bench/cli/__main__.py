"""``python -m bench.cli``: the same as the ``locobench`` console script."""
import sys

from bench.cli import main

sys.exit(main())
