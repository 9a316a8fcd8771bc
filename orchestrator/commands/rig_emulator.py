"""`pamcosim rig-emulator`: serve a plant core over the HIL protocol (see orchestrator.hil.rig_emulator)."""
from orchestrator.hil.rig_emulator import add_parser  # noqa: F401  (the verb lives with the emulator)
