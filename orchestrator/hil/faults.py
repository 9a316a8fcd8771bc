"""Faults the rig emulator injects: parsed from ``KIND[:key=value,...]`` (`FaultSpec`)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class FaultSpec:
    """One injected fault, parsed from ``KIND[:key=value[,key=value...]]``.

    Kinds and keys (times T, D in s counted from the start of the first session):

    ``drop:rate=R[,dir=rx|tx|both]``
        Drop each received (rx) and/or sent (tx) frame with probability R.
    ``corrupt:rate=R[,dir=rx|tx|both]``
        Flip one random bit of each received and/or sent frame (its delimiter
        included) with probability R.
    ``delay:rate=R,ms=D``
        Hold each sent frame back by D ms with probability R (later frames
        queue behind it, as on a serial line).
    ``stall:after=T[,for=D]``
        Stop reading and sending for D s (default: for good); the control
        loop and the watchdog go on.
    ``disconnect:after=T``
        Cut the line: the master's port fails from then on.
    ``reset:after=T``
        Reboot: drop the session, reset the plant, boot again (see
        ``boot_s``) and send a boot HELLO.
    """

    kind: str
    rate: float = 0.0
    ms: float = 0.0
    after: float = 0.0
    duration: float = math.inf
    direction: str = "both"

    KEYS: ClassVar[dict[str, set[str]]] = {
        "drop": {"rate", "dir"},
        "corrupt": {"rate", "dir"},
        "delay": {"rate", "ms"},
        "stall": {"after", "for"},
        "disconnect": {"after"},
        "reset": {"after"},
    }
    OPTIONAL: ClassVar[set[str]] = {"dir", "for"}

    @classmethod
    def parse(cls, text: str) -> FaultSpec:
        kind, _, rest = text.partition(":")
        if kind not in cls.KEYS:
            raise ValueError(f"fault {text!r}: kind must be one of {', '.join(cls.KEYS)}")
        values: dict[str, object] = {}
        for item in filter(None, rest.split(",")):
            key, _, value = item.partition("=")
            if key not in cls.KEYS[kind]:
                raise ValueError(
                    f"fault {text!r}: {kind} takes {', '.join(sorted(cls.KEYS[kind]))}, not {key!r}"
                )
            if key == "dir":
                if value not in ("rx", "tx", "both"):
                    raise ValueError(f"fault {text!r}: dir must be rx, tx or both")
                values["direction"] = value
                continue
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"fault {text!r}: {key}={value!r} is not a number") from None
            if key == "rate" and not 0.0 <= number <= 1.0:
                raise ValueError(f"fault {text!r}: rate must be within 0..1")
            if number < 0.0:
                raise ValueError(f"fault {text!r}: {key} must be >= 0")
            values["duration" if key == "for" else key] = number
        given = {"dir" if k == "direction" else "for" if k == "duration" else k for k in values}
        missing = cls.KEYS[kind] - cls.OPTIONAL - given
        if missing:
            raise ValueError(f"fault {text!r}: missing {', '.join(sorted(missing))}")
        return cls(kind, **values)
