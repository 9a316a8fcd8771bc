"""Faults the rig emulator injects: parsed from ``KIND[:key=value,...]`` (`FaultSpec`), and
applied to the frames of its line (`FaultInjector`)."""
from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import ClassVar, Sequence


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


class FaultInjector:
    """Decides, frame by frame, what the `faults` do to the rig's line.

    The rates of ``drop``, ``corrupt`` and ``delay`` act on every frame (`received`,
    `sent`); the timed faults (``stall``, ``disconnect``, ``reset``) come due by the time
    since the first session (`due`). What it does is counted in `counters` (the rig's
    ``rx_dropped``, ``rx_corrupted``, ``tx_dropped``, ``tx_corrupted``, ``tx_delayed``).
    One `random.Random(seed)` draws every decision, so a seed repeats a run's faults.
    """

    def __init__(self, faults: Sequence[FaultSpec], seed: int | None, counters) -> None:
        self.counters = counters
        self._random = random.Random(seed)
        self._rx_rates = {"drop": 0.0, "corrupt": 0.0}
        self._tx_rates = {"drop": 0.0, "corrupt": 0.0, "delay": 0.0}
        self._delay_s = 0.0
        self._timed: list[FaultSpec] = []
        for fault in faults:
            if fault.kind in ("drop", "corrupt"):
                if fault.direction in ("rx", "both"):
                    self._rx_rates[fault.kind] = fault.rate
                if fault.direction in ("tx", "both"):
                    self._tx_rates[fault.kind] = fault.rate
            elif fault.kind == "delay":
                self._tx_rates["delay"] = fault.rate
                self._delay_s = fault.ms * 1e-3
            else:
                self._timed.append(fault)
        self._timed.sort(key=lambda f: f.after)

    def received(self, encoded: bytes) -> bytes | None:
        """A received encoded frame as the rig gets it: None if dropped, maybe a bit flipped."""
        if self._random.random() < self._rx_rates["drop"]:
            self.counters.rx_dropped += 1
            return None
        if self._random.random() < self._rx_rates["corrupt"]:
            self.counters.rx_corrupted += 1
            return self._flip_bit(encoded)
        return encoded

    def sent(self, encoded: bytes) -> tuple[bytes | None, float]:
        """A frame the rig sends, as it goes out (None if dropped), and the extra delay [s]."""
        if self._random.random() < self._tx_rates["drop"]:
            self.counters.tx_dropped += 1
            return None, 0.0
        if self._random.random() < self._tx_rates["corrupt"]:
            self.counters.tx_corrupted += 1
            encoded = self._flip_bit(encoded)
        if self._random.random() < self._tx_rates["delay"]:
            self.counters.tx_delayed += 1
            return encoded, self._delay_s
        return encoded, 0.0

    def due(self, elapsed_s: float) -> list[FaultSpec]:
        """The timed faults whose time has come `elapsed_s` after the first session, in order."""
        due = []
        while self._timed and self._timed[0].after <= elapsed_s:
            due.append(self._timed.pop(0))
        return due

    def _flip_bit(self, encoded: bytes) -> bytes:
        damaged = bytearray(encoded)
        position = self._random.randrange(len(damaged) * 8)
        damaged[position // 8] ^= 1 << (position % 8)
        return bytes(damaged)
