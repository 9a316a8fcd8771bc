"""`pamcosim rig-emulator`: serve a plant core over the HIL protocol (the program
`orchestrator.hil.rig_emulator`, with the same options)."""
from __future__ import annotations


#: the one line `pamcosim --help` shows for this verb
HELP = "serve a plant core over the HIL serial protocol on a pty or socket"


def add_parser(sub):
    from orchestrator.hil.rig_emulator import build_parser, run

    parser = sub.add_parser("rig-emulator", help=HELP)
    build_parser(parser)
    parser.set_defaults(handler=run)
    return parser
