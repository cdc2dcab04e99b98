"""The ATI Net F/T box: the RDT (Raw Data Transfer) protocol over UDP, in its own thread.

RDT (ATI Net F/T manual, "RDT interface"): the host sends 8-byte requests to UDP port 49152,
big-endian ``uint16 command_header = 0x1234, uint16 command, uint32 sample_count``; commands
0 = stop streaming, 2 = start high-speed real-time streaming (``sample_count`` 0: unbounded),
0x42 = set software bias (tare: later readings are relative to the current load). The box
answers each sample with a 36-byte big-endian record::

    uint32 rdt_sequence, uint32 ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz (counts)

``rdt_sequence`` counts the UDP records sent; a jump larger than one is a gap (lost packets),
counted here. ``status`` is the box's system status code: 0 while the sensor and the box are
healthy; a set bit reports an error the box detected (a saturated gauge, a supply or
temperature out of range, a bad calibration, ...; the Net F/T manual's "system status code"
table). The receiving thread latches the first record with a non-zero ``status``
(:attr:`NetFTStream.status_fault`) so that a flag set between two control cycles is not
missed; the driver treats it as a fault. Counts become SI units through the rig file's
``counts_per_force`` (counts/N) and ``counts_per_torque`` (counts/(N m)); readings are
rotated into B's axes by ``R_BS``.
"""

from __future__ import annotations

import select
import socket
import struct
import threading
import time
from dataclasses import dataclass

import numpy as np

from dexroll.hardware.drivers.faults import FTFault
from dexroll.hardware.drivers.rig import ForceTorque

RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START = 0x0002
CMD_BIAS = 0x0042
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">IIIiiiiii")  # 36 bytes
#: Records read from the socket in one pass of the receiving thread (the backlog drained).
DRAIN_MAX = 256


def request(command: int, sample_count: int = 0) -> bytes:
    """An RDT request, 8 bytes."""
    return REQUEST.pack(RDT_HEADER, command, sample_count)


@dataclass(frozen=True)
class RDTRecord:
    """One decoded RDT record (counts, as the box sent it)."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]

    def to_dict(self) -> dict:
        return {"rdt_sequence": self.rdt_sequence, "ft_sequence": self.ft_sequence,
                "status": self.status, "counts": list(self.counts)}

    @classmethod
    def unpack(cls, data: bytes) -> RDTRecord:
        """Decode a 36-byte record (ValueError on any other length)."""
        if len(data) != RECORD.size:
            raise ValueError(f"RDT record must be {RECORD.size} bytes, got {len(data)}")
        v = RECORD.unpack(data)
        return cls(v[0], v[1], v[2], tuple(v[3:]))


@dataclass(frozen=True)
class WrenchReading:
    """The newest wrench of the stream.

    Attributes
    ----------
    t : float
        ``time.perf_counter()`` at reception, s.
    force : (3,) float
        N, in B's axes.
    torque : (3,) float
        N m about the sensor origin, B's axes.
    rdt_sequence, status : int
    """

    t: float
    force: np.ndarray
    torque: np.ndarray
    rdt_sequence: int
    status: int

    def to_dict(self) -> dict:
        return {"t": self.t, "force": self.force.tolist(), "torque": self.torque.tolist(),
                "rdt_sequence": self.rdt_sequence, "status": self.status}


@dataclass(frozen=True)
class StreamStats:
    """Counters of the stream: records received, sequence gaps (records lost), bad records."""

    received: int
    gaps: int
    lost: int
    bad: int

    def to_dict(self) -> dict:
        return {"received": self.received, "gaps": self.gaps, "lost": self.lost,
                "bad": self.bad}


class NetFTStream:
    """The RDT stream of one Net F/T box, received in a daemon thread.

    Parameters
    ----------
    cfg : ForceTorque
        The rig file's ``[ft]``.
    """

    def __init__(self, cfg: ForceTorque):
        self.cfg = cfg
        self.device = f"Net F/T {cfg.host}:{cfg.port}"
        R = cfg.R_BS
        self._scale_f = R / cfg.counts_per_force
        self._scale_t = R / cfg.counts_per_torque
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.connect((cfg.host, cfg.port))
        except OSError as exc:
            raise FTFault(self.device, f"unreachable ({exc.strerror or exc})") from None
        self.sock.setblocking(False)  # the thread waits in select(), then drains the queue
        self._lock = threading.Lock()
        self._latest: WrenchReading | None = None
        self._received = self._gaps = self._lost = self._bad = 0
        self._last_seq: int | None = None
        self._seq_time = float("nan")  # perf_counter when rdt_sequence last advanced
        self._error: str | None = None
        self._status_fault: tuple[int, int] | None = None
        self._stop = threading.Event()
        self._new = threading.Condition(self._lock)
        self._thread = threading.Thread(target=self._run, name="netft-rdt", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ commands
    def _send(self, command: int) -> None:
        try:
            self.sock.send(request(command))
        except OSError as exc:
            raise FTFault(self.device, f"unreachable ({exc.strerror or exc})") from None

    def start(self, wait: float = 0.5) -> WrenchReading:
        """Start unbounded streaming and wait for the first record.

        Raises
        ------
        FTFault
            No record within ``wait`` seconds (host unreachable, wrong port, box off).
        """
        self._send(CMD_START)
        first = self.wait_newer(-1, wait)
        if first is None:
            raise FTFault(self.device, f"no RDT data within {wait:g} s (unreachable?)")
        return first

    def stop(self) -> None:
        """Ask the box to stop streaming (best effort)."""
        try:
            self.sock.send(request(CMD_STOP))
        except OSError:
            pass

    def bias(self) -> None:
        """Software bias (tare): later readings are relative to the present load."""
        self._send(CMD_BIAS)

    # ------------------------------------------------------------------ readings
    def latest(self) -> WrenchReading | None:
        """The newest reading (None before the first)."""
        with self._lock:
            return self._latest

    def wait_newer(self, sequence: int, timeout: float) -> WrenchReading | None:
        """Block until a record with ``rdt_sequence != sequence`` arrives, or timeout."""
        deadline = time.perf_counter() + timeout
        with self._new:
            while self._latest is None or self._latest.rdt_sequence == sequence:
                left = deadline - time.perf_counter()
                if left <= 0:
                    return None
                self._new.wait(left)
            return self._latest

    @property
    def sequence_time(self) -> float:
        """``perf_counter`` time at which ``rdt_sequence`` last advanced (NaN: never)."""
        with self._lock:
            return self._seq_time

    @property
    def status_fault(self) -> tuple[int, int] | None:
        """``(rdt_sequence, status)`` of the first record with a non-zero status word since
        streaming started (None: every record said 0)."""
        with self._lock:
            return self._status_fault

    @property
    def error(self) -> str | None:
        """A socket error seen by the thread (None if none)."""
        return self._error

    def stats(self) -> StreamStats:
        with self._lock:
            return StreamStats(self._received, self._gaps, self._lost, self._bad)

    # ------------------------------------------------------------------ thread
    def _run(self) -> None:
        sock, size = self.sock, RECORD.size
        while not self._stop.is_set():
            if not select.select([sock], [], [], 0.005)[0]:
                continue
            # Drain what queued while this thread was not scheduled (a loaded host): only the
            # newest record is the present wrench; handing the older ones out one per pass
            # would feed the grip-force loop readings that lag by the backlog.
            chunks = []
            while len(chunks) < DRAIN_MAX:
                try:
                    chunks.append(sock.recv(64))
                except (BlockingIOError, InterruptedError):
                    break
                except OSError as exc:  # e.g. ICMP port unreachable on a connected socket
                    self._error = exc.strerror or str(exc)
                    time.sleep(0.005)
                    break
            now = time.perf_counter()
            newest = None
            with self._new:
                for data in chunks:
                    if len(data) != size:
                        self._bad += 1
                        continue
                    newest = v = RECORD.unpack(data)
                    seq = v[0]
                    last = self._last_seq
                    if last is None or seq != last:
                        self._seq_time = now
                    if last is not None:
                        jump = (seq - last) & 0xFFFFFFFF
                        if 1 < jump < 0x80000000:
                            self._gaps += 1
                            self._lost += jump - 1
                    self._last_seq = seq
                    self._received += 1
                    if v[2] and self._status_fault is None:
                        self._status_fault = (seq, v[2])
                if newest is None:
                    continue
                v = newest
                f = self._scale_f @ np.array(v[3:6], float)
                tau = self._scale_t @ np.array(v[6:9], float)
                self._latest = WrenchReading(now, f, tau, v[0], v[2])
                self._new.notify_all()

    def close(self) -> None:
        """Stop streaming, end the thread, close the socket (idempotent)."""
        if self._stop.is_set():
            return
        self.stop()
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.sock.close()
