"""``python -m orchestrator.cli``: the same as ``pamcosim``."""
import sys

from orchestrator.cli import main

sys.exit(main())
