"""`HilSlave`: a real rig (or the rig emulator) behind a serial line, as a `Slave`.

One `do_step` is one exchange: a COMMAND carrying the inputs, answered by a
TELEMETRY of the same sequence number carrying the rig's latest sensor sample.
The rig runs in real time on its own clock: the outputs after ``do_step(t, h)``
are the sensors as sampled when the COMMAND arrived (at most one rig tick old),
not a prediction at ``t + h``; in a closed loop this is the usual one-sample
delay of a digital controller. The master paces the steps (see
`orchestrator.cosim.pacing.RealTimePacer`).
"""
from __future__ import annotations

import math
import select
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import serial

from orchestrator.hil.protocol import (
    PROTOCOL_VERSION,
    Command,
    Fault,
    FaultCode,
    FrameDecoder,
    Hello,
    HelloRequest,
    MessageType,
    ProtocolError,
    Safe,
    SEQUENCE_MODULUS,
    Telemetry,
    TelemetryStatus,
    decode_message,
    encode_message,
)
from orchestrator.cosim.slave import Slave, SlaveError, check_stepper_arguments
from orchestrator.hil.schema import Schema
from orchestrator.signals import Signal
from orchestrator.signals import default_display

FLOAT32_MAX = 3.4028234663852886e38


class HilLinkError(SlaveError):
    """A fault on the HIL link; `fault` names its kind.

    Kinds: ``open failed``, ``handshake timeout``, ``protocol version``,
    ``schema mismatch``, ``corrupt frames``, ``lost frames``, ``stall``,
    ``disconnect``, ``rig reset``, ``rig watchdog``, ``rig fault``,
    ``protocol error``.
    """

    def __init__(self, message: str, fault: str) -> None:
        super().__init__(message)
        self.fault = fault


#: round-trip times kept for the percentiles in `LinkStatistics.summary`
ROUND_TRIPS_KEPT = 1 << 18


@dataclass
class LinkStatistics:
    """Counters of one HIL session.

    Attributes
    ----------
    hello_requests : int
        HELLO_REQUESTs sent during the handshake.
    steps : int
        Exchanges attempted (calls of ``do_step``).
    commands_sent : int
        COMMAND frames written, retransmissions included.
    retransmissions : int
        COMMANDs written again because their TELEMETRY did not come in time.
    lost_frames : int
        Attempts that got no TELEMETRY in time (a COMMAND or its answer lost).
    lost_steps : int
        Steps that ended without a TELEMETRY; their outputs are held.
    consecutive_lost_steps : int
        Lost steps since the last TELEMETRY.
    corrupt_frames : int
        Received frames that failed COBS, CRC or payload decoding.
    late_frames : int
        TELEMETRY received for an earlier step (late answers, duplicates).
    round_trip_s : deque of float
        Per successful step, time from the first COMMAND write to its TELEMETRY [s]; the
        newest `ROUND_TRIPS_KEPT` (about 14 min at 200 Hz), so a long run's memory stays bounded.
    safe_acknowledged : bool
        Whether the rig answered the last SAFE.
    """

    hello_requests: int = 0
    steps: int = 0
    commands_sent: int = 0
    retransmissions: int = 0
    lost_frames: int = 0
    lost_steps: int = 0
    consecutive_lost_steps: int = 0
    corrupt_frames: int = 0
    late_frames: int = 0
    round_trip_s: deque = field(default_factory=lambda: deque(maxlen=ROUND_TRIPS_KEPT))
    safe_acknowledged: bool = False

    def summary(self) -> dict[str, float | int | bool]:
        """Counters and round-trip percentiles, with units in the key names."""
        if self.round_trip_s:
            rtt_ms = np.asarray(self.round_trip_s) * 1e3
            p50, p99 = np.percentile(rtt_ms, [50.0, 99.0])
            rtt_max = float(rtt_ms.max())
        else:
            p50 = p99 = rtt_max = math.nan
        return {
            "hello_requests": self.hello_requests,
            "steps": self.steps,
            "commands_sent": self.commands_sent,
            "retransmissions": self.retransmissions,
            "lost_frames": self.lost_frames,
            "lost_steps": self.lost_steps,
            "consecutive_lost_steps": self.consecutive_lost_steps,
            "corrupt_frames": self.corrupt_frames,
            "late_frames": self.late_frames,
            "round_trip_p50_ms": float(p50),
            "round_trip_p99_ms": float(p99),
            "round_trip_max_ms": rtt_max,
            "safe_acknowledged": self.safe_acknowledged,
        }


class HilSlave(Slave):
    """The plant as a rig behind a serial port, speaking docs/hil-protocol.md.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyACM0``, a pty) or a pyserial URL (``socket://host:port``).
    expected : Schema
        The schema the rig must announce, e.g.
        ``Schema.from_model_description("PamAntagonisticArm.fmu")``. A rig whose
        schema hash differs is refused before any COMMAND is sent.
    name : str
        Instance name in the system, used in error messages.
    step_size : float
        Communication period [s]; sent to the rig, whose watchdog counts in it.
    baudrate : int
        Line rate of a real serial port (ignored by ptys and sockets).
    handshake_timeout : float
        How long `setup` keeps sending HELLO_REQUESTs [s]; boards that reset
        when the port opens need a few seconds.
    hello_interval : float
        Time between HELLO_REQUESTs during the handshake [s].
    reply_deadline : float, optional
        Longest a step may wait for its TELEMETRY [s]; default `step_size`.
    max_retries : int
        Retransmissions of a COMMAND within its step; attempts are spaced
        ``reply_deadline / (max_retries + 1)`` apart (default 1: a COMMAND not
        answered within half a period is sent again).
    stall_steps : int
        Consecutive steps without a TELEMETRY that make a fault ("stall" when
        nothing came at all, else "corrupt frames").
    window_steps, max_corrupt_frames, max_lost_frames : int
        More than `max_corrupt_frames` corrupt frames, or more than
        `max_lost_frames` unanswered attempts, within the last `window_steps`
        steps is a fault.
    write_timeout : float
        A write that cannot complete within this time is a stall [s]. It is
        generous because pyserial also reports a completed write as timed
        out when the process was descheduled for longer than this.

    Notes
    -----
    On a fault `do_step` raises `HilLinkError` (a `SlaveError`) whose message
    names the fault; unless the link itself is gone it sends SAFE first.
    `terminate` sends SAFE and closes the port. The rig takes no parameters.
    """

    def __init__(
        self,
        port: str,
        expected: Schema,
        *,
        name: str = "plant",
        step_size: float = 0.005,
        baudrate: int = 115200,
        handshake_timeout: float = 5.0,
        hello_interval: float = 0.1,
        reply_deadline: float | None = None,
        max_retries: int = 1,
        stall_steps: int = 2,
        window_steps: int = 100,
        max_corrupt_frames: int = 10,
        max_lost_frames: int = 10,
        write_timeout: float = 0.1,
    ) -> None:
        checks = {
            "step_size": step_size > 0,
            "baudrate": isinstance(baudrate, int) and baudrate > 0,
            "handshake_timeout": handshake_timeout > 0,
            "hello_interval": hello_interval > 0,
            "reply_deadline": reply_deadline is None or reply_deadline > 0,
            "max_retries": max_retries >= 0,
            "stall_steps": stall_steps >= 1,
            "window_steps": window_steps >= 1,
            "max_corrupt_frames": max_corrupt_frames >= 0,
            "max_lost_frames": max_lost_frames >= 0,
            "write_timeout": write_timeout > 0,
        }
        for parameter, valid in checks.items():
            if not valid:
                raise ValueError(f"{name}: invalid {parameter} = {locals()[parameter]!r}")
        self.port = port
        self.expected = expected
        self.name = name
        self.step_size = float(step_size)
        self.baudrate = baudrate
        self.handshake_timeout = handshake_timeout
        self.hello_interval = hello_interval
        self.reply_deadline = float(reply_deadline) if reply_deadline else self.step_size
        self.max_retries = max_retries
        self.stall_steps = stall_steps
        self.window_steps = window_steps
        self.max_corrupt_frames = max_corrupt_frames
        self.max_lost_frames = max_lost_frames
        self.write_timeout = write_timeout
        #: inputs and outputs as announced by the rig (set by `setup`)
        self.inputs: tuple[Signal, ...] = ()
        self.outputs: tuple[Signal, ...] = ()
        #: the rig's HELLO (set by `setup`)
        self.hello: Hello | None = None
        self.stats = LinkStatistics()
        #: status of the last TELEMETRY
        self.rig_status = TelemetryStatus(0)
        #: rig_time_us of the last TELEMETRY
        self.rig_time_us = 0
        self._serial: serial.SerialBase | None = None
        self._decoder = FrameDecoder()
        self._received: deque = deque()
        self._seq = 0
        self._handshake_seqs: set[int] = set()
        self._inputs: tuple[float, ...] | None = None
        self._outputs: tuple[float, ...] = ()
        self._failure: HilLinkError | None = None
        self._link_down = False
        self._bytes_in_lost_run = 0
        self._corrupt_in_lost_run = 0
        self._window_lost: deque[int] = deque(maxlen=window_steps)
        self._window_corrupt: deque[int] = deque(maxlen=window_steps)
        self._bytes_received = 0
        self._last_corruption = ""

    # ------------------------------------------------------------------ Slave

    def setup(self, start_time: float, parameters: Mapping[str, object]) -> None:
        """Open the port and handshake; refuse a rig whose schema differs from `expected`."""
        if parameters:
            raise SlaveError(
                f"{self.name}: a HIL rig takes no parameters, got {', '.join(sorted(parameters))}"
            )
        try:
            self._serial = serial.serial_for_url(
                self.port, baudrate=self.baudrate, timeout=0, write_timeout=self.write_timeout
            )
            self._serial.fileno()
        except (serial.SerialException, ValueError, OSError, NotImplementedError) as error:
            self._close()
            raise HilLinkError(f"{self.name}: open failed: {self.port}: {error}", "open failed")
        except AttributeError:
            self._close()
            raise HilLinkError(
                f"{self.name}: open failed: {self.port} gives no file descriptor to wait on;"
                " use a device path or socket://",
                "open failed",
            ) from None
        self._handshake()

    def set_inputs(self, values: Sequence[float]) -> None:
        values = tuple(float(v) for v in values)
        if len(values) != len(self.inputs):
            raise SlaveError(
                f"{self.name}: {len(values)} inputs given, the rig takes {len(self.inputs)}"
            )
        self._accept_inputs(values)

    def _accept_inputs(self, values: tuple[float, ...]) -> None:
        """Keep `values` (one float per input) for the next COMMAND, if each fits a float32."""
        if not all(abs(value) <= FLOAT32_MAX for value in values):
            for signal, value in zip(self.inputs, values):
                if not abs(value) <= FLOAT32_MAX:
                    raise SlaveError(f"{self.name}: input {signal.name} = {value!r} is not a finite float32")
        self._inputs = values

    def stepper(self, source: np.ndarray, input_index: np.ndarray, outputs: np.ndarray):
        """One exchange per call on buffers bound once (see `Slave.stepper`): the inputs are
        gathered into a preallocated vector and sent as one COMMAND, the TELEMETRY's sensor
        sample is written into `outputs`."""
        check_stepper_arguments(self, source, input_index, outputs)
        gathered = np.empty(len(input_index))
        accept, exchange = self._accept_inputs, self.do_step

        def step(t: float, h: float) -> None:
            source.take(input_index, out=gathered)
            accept(tuple(gathered.tolist()))
            exchange(t, h)
            outputs[:] = self._outputs

        return step

    def do_step(self, current_time: float, step_size: float) -> None:
        """One COMMAND/TELEMETRY exchange, bounded by `reply_deadline`."""
        if self._failure is not None:
            raise self._failure
        if self._serial is None or self.hello is None:
            raise SlaveError(f"{self.name}: do_step before setup")
        if self._inputs is None:
            raise SlaveError(f"{self.name}: do_step before set_inputs")
        self.stats.steps += 1
        seq = self._next_seq()
        frame = encode_message(Command(self._inputs), seq)
        corrupt_before = self.stats.corrupt_frames
        bytes_before = self._bytes_received
        attempt_timeout = self.reply_deadline / (self.max_retries + 1)
        first_write = time.perf_counter()
        step_deadline = first_write + self.reply_deadline
        lost = 0
        reply = None
        for attempt in range(self.max_retries + 1):
            if attempt:
                self.stats.retransmissions += 1
            self._write(frame, f"COMMAND seq {seq}")
            self.stats.commands_sent += 1
            now = time.perf_counter()
            reply = self._await_telemetry(seq, min(now + attempt_timeout, step_deadline))
            if reply is not None:
                self.stats.round_trip_s.append(time.perf_counter() - first_write)
                break
            lost += 1
            if time.perf_counter() >= step_deadline:
                break
        self.stats.lost_frames += lost
        corrupt = self.stats.corrupt_frames - corrupt_before
        self._window_lost.append(lost)
        self._window_corrupt.append(corrupt)
        if reply is None:
            self.stats.lost_steps += 1
            self.stats.consecutive_lost_steps += 1
            self._bytes_in_lost_run += self._bytes_received - bytes_before
            self._corrupt_in_lost_run += corrupt
        else:
            self.stats.consecutive_lost_steps = 0
            self._bytes_in_lost_run = self._corrupt_in_lost_run = 0
            self._outputs = reply.outputs
            self.rig_status = reply.status
            self.rig_time_us = reply.rig_time_us
        self._check_thresholds(seq)

    def get_outputs(self) -> Sequence[float]:
        """The last sensor sample (from the HELLO until the first TELEMETRY)."""
        if self.hello is None:
            raise SlaveError(f"{self.name}: get_outputs before setup")
        return self._outputs

    def statistics(self) -> dict[str, float | int | bool | str]:
        """Link statistics (`LinkStatistics.summary`) and what the rig announced."""
        rig = {}
        if self.hello is not None:
            rig = {
                "rig_schema_hash": f"0x{self.hello.schema_hash:08X}",
                "rig_tick_us": self.hello.tick_us,
                "rig_watchdog_periods": self.hello.watchdog_periods,
            }
        failure = {"fault": self._failure.fault} if self._failure is not None else {}
        return {**self.stats.summary(), **rig, **failure}

    def terminate(self) -> None:
        """Send SAFE (and wait up to `reply_deadline` for its answer), then close the port."""
        if self._serial is not None and not self._link_down:
            try:
                self._send_safe(wait=True)
            except HilLinkError:
                pass
        self._close()

    # ------------------------------------------------------------- internals

    def _next_seq(self) -> int:
        self._seq = self._seq % (SEQUENCE_MODULUS - 1) + 1  # 1 .. 2**32-1, never 0
        return self._seq

    def _close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                pass
            self._serial = None

    def _handshake(self) -> None:
        period_us = round(self.step_size * 1e6)
        deadline = time.perf_counter() + self.handshake_timeout
        try:
            self._serial.reset_input_buffer()
        except (serial.SerialException, OSError) as error:
            self._fail("disconnect", f"cannot flush {self.port}: {error}", link_down=True)
        self._write(b"\x00", "delimiter")  # ends any partial frame the rig holds
        next_request = time.perf_counter()
        while True:
            now = time.perf_counter()
            if now >= deadline:
                self._fail(
                    "handshake timeout",
                    f"no HELLO from the rig on {self.port} within {self.handshake_timeout} s"
                    f" ({self.stats.hello_requests} HELLO_REQUESTs sent)",
                    link_down=False,
                )
            if now >= next_request:
                seq = self._next_seq()
                self._handshake_seqs.add(seq)
                self._write(
                    encode_message(HelloRequest(PROTOCOL_VERSION, period_us), seq), "HELLO_REQUEST"
                )
                self.stats.hello_requests += 1
                next_request = now + self.hello_interval
            for frame, message in self._receive(min(next_request, deadline)):
                if frame.seq not in self._handshake_seqs:
                    continue  # boot HELLO, or answers from an earlier session
                if isinstance(message, Hello):
                    self._accept_hello(message)
                    return
                if isinstance(message, Fault) and message.code == FaultCode.BAD_VERSION:
                    self._fail(
                        "protocol version",
                        f"the rig refused protocol version {PROTOCOL_VERSION}: {message.text}",
                        link_down=False,
                    )

    def _accept_hello(self, hello: Hello) -> None:
        if hello.protocol_version != PROTOCOL_VERSION:
            self._fail(
                "protocol version",
                f"the rig speaks protocol version {hello.protocol_version}, this master"
                f" {PROTOCOL_VERSION}",
                link_down=False,
            )
        try:
            announced = Schema.parse(hello.schema_text)
        except ValueError as error:
            self._fail("protocol error", f"the rig's HELLO schema is malformed: {error}", False)
        consistent = (
            announced.hash == hello.schema_hash
            and len(announced.inputs) == hello.n_inputs
            and len(announced.outputs) == len(hello.outputs)
        )
        if not consistent:
            self._fail(
                "protocol error",
                f"the rig's HELLO is inconsistent: hash 0x{hello.schema_hash:08X}, its text hashes"
                f" to 0x{announced.hash:08X}; counts {hello.n_inputs}/{len(hello.outputs)},"
                f" text {len(announced.inputs)}/{len(announced.outputs)}",
                link_down=False,
            )
        if hello.schema_hash != self.expected.hash:
            self._fail(
                "schema mismatch",
                f"rig schema hash 0x{hello.schema_hash:08X} differs from the expected"
                f" 0x{self.expected.hash:08X}: " + "; ".join(self.expected.differences(announced)),
                link_down=False,
            )
        # names and units from the rig; display units, descriptions and starts from `expected`
        self.inputs = _merge(announced.inputs, self.expected.inputs)
        self.outputs = _merge(announced.outputs, self.expected.outputs)
        self.hello = hello
        self._outputs = hello.outputs

    def _await_telemetry(self, seq: int, until: float) -> Telemetry | None:
        while True:
            for frame, message in self._receive(until):
                if isinstance(message, Telemetry):
                    if frame.seq == seq:
                        if len(message.outputs) != len(self.outputs):
                            self._fail(
                                "protocol error",
                                f"TELEMETRY seq {seq} has {len(message.outputs)} outputs,"
                                f" the schema {len(self.outputs)}",
                                link_down=False,
                            )
                        return message
                    if _seq_before(frame.seq, seq):
                        self.stats.late_frames += 1
                    else:
                        self._fail(
                            "protocol error",
                            f"TELEMETRY for seq {frame.seq}, which was never sent (at seq {seq})",
                            link_down=False,
                        )
                elif isinstance(message, Hello):
                    if frame.seq == 0:
                        self._fail(
                            "rig reset",
                            "the rig sent a boot HELLO (seq 0) during the session: it was reset",
                            link_down=False,
                        )
                    if frame.seq not in self._handshake_seqs:  # else: a late handshake answer
                        self._fail(
                            "protocol error",
                            f"HELLO for seq {frame.seq}, which was no HELLO_REQUEST",
                            link_down=False,
                        )
                elif isinstance(message, Fault):
                    self._rig_fault(frame.seq, message)
                else:
                    self._count_corrupt(f"unexpected {MessageType(frame.type).name} from the rig")
            if time.perf_counter() >= until:
                return None

    def _rig_fault(self, seq: int, fault: Fault) -> None:
        about = f"in answer to seq {seq}" if seq else "unsolicited"
        if fault.code == FaultCode.NO_SESSION:
            self._fail(
                "rig reset",
                f"the rig has no session ({about}: NO_SESSION: {fault.text}): it was reset",
                link_down=False,
            )
        if fault.code == FaultCode.WATCHDOG:
            self._fail(
                "rig watchdog",
                f"the rig's watchdog put it in its safe state ({about}: {fault.text})",
                link_down=False,
            )
        self._fail("rig fault", f"{fault.code_name} {about}: {fault.text}", link_down=False)

    def _receive(self, until: float):
        """Yield ``(frame, message)`` pairs until `until` (perf_counter) or the first batch."""
        while not self._received:
            remaining = until - time.perf_counter()
            try:
                ready, _, _ = select.select([self._serial.fileno()], [], [], max(remaining, 0.0))
                data = self._serial.read(4096) if ready else b""
            except (serial.SerialException, OSError, ValueError) as error:
                self._fail("disconnect", f"reading {self.port} failed: {error}", link_down=True)
            if data:
                self._bytes_received += len(data)
                rejected_before = self._decoder.corrupt_frames
                frames = self._decoder.feed(data)
                if self._decoder.corrupt_frames != rejected_before:
                    self.stats.corrupt_frames += self._decoder.corrupt_frames - rejected_before
                    self._last_corruption = self._decoder.last_error
                for frame in frames:
                    try:
                        self._received.append((frame, decode_message(frame)))
                    except ProtocolError as error:
                        self._count_corrupt(str(error))
            elif remaining <= 0:
                return
        while self._received:
            yield self._received.popleft()

    def _count_corrupt(self, reason: str) -> None:
        self.stats.corrupt_frames += 1
        self._last_corruption = reason

    def _write(self, data: bytes, what: str) -> None:
        try:
            self._serial.write(data)
        except serial.SerialTimeoutException:
            self._fail(
                "stall",
                f"writing {what} to {self.port} blocked for {self.write_timeout * 1e3:.0f} ms",
                link_down=True,
            )
        except (serial.SerialException, OSError) as error:
            self._fail("disconnect", f"writing {what} to {self.port} failed: {error}", link_down=True)

    def _check_thresholds(self, seq: int) -> None:
        if self.stats.consecutive_lost_steps >= self.stall_steps:
            steps = self.stats.consecutive_lost_steps
            waited = f"{steps} consecutive periods ({steps * self.reply_deadline * 1e3:.1f} ms)"
            if self._corrupt_in_lost_run:
                self._fail(
                    "corrupt frames",
                    f"no valid TELEMETRY for {waited}; {self._corrupt_in_lost_run} corrupt frames"
                    f" received (last: {self._last_corruption})",
                    link_down=False,
                )
            self._fail(
                "stall",
                f"no TELEMETRY for {waited} up to seq {seq}; "
                + ("the rig sent nothing" if not self._bytes_in_lost_run
                   else f"{self._bytes_in_lost_run} bytes received, none of them its answer"),
                link_down=False,
            )
        corrupt = sum(self._window_corrupt)
        if corrupt > self.max_corrupt_frames:
            self._fail(
                "corrupt frames",
                f"{corrupt} corrupt frames within the last {len(self._window_corrupt)} steps"
                f" (limit {self.max_corrupt_frames}; last: {self._last_corruption})",
                link_down=False,
            )
        lost = sum(self._window_lost)
        if lost > self.max_lost_frames:
            self._fail(
                "lost frames",
                f"{lost} COMMANDs unanswered within the last {len(self._window_lost)} steps"
                f" (limit {self.max_lost_frames})",
                link_down=False,
            )

    def _send_safe(self, wait: bool) -> None:
        seq = self._next_seq()
        self.stats.safe_acknowledged = False
        self._write(encode_message(Safe(), seq), "SAFE")
        if not wait:
            return
        until = time.perf_counter() + self.reply_deadline
        while time.perf_counter() < until:
            for frame, message in self._receive(until):
                if isinstance(message, Telemetry) and frame.seq == seq:
                    self.stats.safe_acknowledged = bool(message.status & TelemetryStatus.SAFE_INPUTS)
                    return

    def _fail(self, fault: str, detail: str, link_down: bool) -> None:
        """Raise `HilLinkError`; first send SAFE if the link still works."""
        self._link_down = self._link_down or link_down
        if self._link_down:
            after = "the link is down: the rig's own watchdog must bring it to its safe state"
        else:
            try:
                self._send_safe(wait=False)
                after = "SAFE sent to the rig"
            except HilLinkError:
                after = "sending SAFE failed: the rig's own watchdog must bring it to its safe state"
        self._failure = HilLinkError(f"{self.name}: HIL {fault}: {detail}; {after}", fault)
        raise self._failure


def _merge(announced: Sequence[Signal], expected: Sequence[Signal]) -> tuple[Signal, ...]:
    """Names and units of the rig; display unit, description and start of `expected`
    (display units by `orchestrator.signals.default_display` where it has none)."""
    merged = []
    for a, e in zip(announced, expected):
        display, factor = (e.display_unit, e.display_factor) if e.display_unit else default_display(a.unit)
        merged.append(Signal(a.name, a.unit, display, e.description, e.start, factor))
    return tuple(merged)


def _seq_before(a: int, b: int) -> bool:
    """Whether sequence number `a` precedes `b` (modulo 2**32)."""
    return 0 < (b - a) % SEQUENCE_MODULUS < SEQUENCE_MODULUS // 2
