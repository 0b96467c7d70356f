"""CAN bus-load calculator: does a machine's cycle, axis count and PDO sizes fit its bitrate?

Classic CAN, 11-bit identifiers.  A data frame with ``n`` data bytes is ``47 + 8 n`` bits
(SOF, identifier, control, CRC, ACK, EOF and the 3-bit intermission) and at most
``47 + 8 n + floor((33 + 8 n) / 4)`` bits with worst-case bit stuffing
(135 bits for 8 bytes).

Per cycle the bus carries, averaged over the steady state (:func:`pdo_frames_per_cycle`):

* one SYNC (0 bytes);
* per axis, every TPDO divided by its transmission type (1 = every SYNC, N = every N-th
  SYNC: 1/N frame per cycle);
* per axis, every RPDO as the driver sends it: ``send = "cycle"`` one frame per cycle
  (whatever its transmission type: for an RPDO, CiA 301 types 1..240 all mean "apply at
  the next SYNC", not a rate); ``send = "on_change"`` one frame per ``refresh_cycles``
  cycles, its periodic refresh.  The extra frames in the cycles where its content changes
  (state-machine steps, mode switches: a handful per enable, none while a job runs) are
  transients, not steady-state load, and are not counted;
* the heartbeats of the drives and of the master (1 byte each) averaged over the cycle.

A configuration fits when the worst-case load is at most :data:`MAX_LOAD` (70 %, the
usual ceiling that leaves room for SDO, EMCY, the on-change transients and
retransmissions).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .config.model import Machine
from .config.profiles import load_drive_profile

MAX_LOAD = 0.70


def frame_bits(data_bytes: int, *, worst_case: bool = True) -> int:
    """Bits on the wire for one classic CAN frame with an 11-bit identifier."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0-8 data bytes, not {data_bytes}")
    nominal = 47 + 8 * data_bytes
    return nominal + (33 + 8 * data_bytes) // 4 if worst_case else nominal


@dataclass(frozen=True)
class BusLoad:
    bus: str
    bitrate_bps: int
    cycle_s: float
    axes: int
    frames_per_cycle: float
    bits_per_cycle_nominal: float
    bits_per_cycle_worst: float

    @property
    def load_worst(self) -> float:
        return self.bits_per_cycle_worst / (self.bitrate_bps * self.cycle_s)

    @property
    def load_nominal(self) -> float:
        return self.bits_per_cycle_nominal / (self.bitrate_bps * self.cycle_s)

    @property
    def fits(self) -> bool:
        return self.load_worst <= MAX_LOAD

    @property
    def shortest_cycle_s(self) -> float:
        """The shortest cycle at which this traffic stays under MAX_LOAD."""
        return self.bits_per_cycle_worst / (self.bitrate_bps * MAX_LOAD)


def pdo_frames_per_cycle(pdo: Any) -> float:
    """Average frames per cycle of one PDO of a CiA 402 drive profile (see the module docstring)."""
    if pdo.direction == "rpdo":
        if getattr(pdo, "send", "cycle") == "on_change":
            return 1.0 / float(pdo.refresh_cycles)
        return 1.0
    return 1.0 / float(pdo.transmission) if 1 <= pdo.transmission <= 240 else 1.0


def bus_loads(machine: Machine, cycle_s: float | None = None) -> list[BusLoad]:
    """Bus load of every CANopen bus of ``machine`` (Modbus buses are skipped)."""
    cycle = machine.cycle_s if cycle_s is None else cycle_s
    out = []
    for bus in machine.buses.values():
        if bus.driver != "cia402":
            continue
        axes = [a for a in machine.axes.values() if a.bus == bus.name]
        frames = 1.0  # the SYNC
        nom, wst = float(frame_bits(0, worst_case=False)), float(frame_bits(0))
        master_hb = None
        for a in axes:
            prof: Any = load_drive_profile(a.drive)
            for pdo in (*prof.rpdos, *prof.tpdos):
                rate = pdo_frames_per_cycle(pdo)
                frames += rate
                nom += frame_bits(pdo.payload_bytes, worst_case=False) * rate
                wst += frame_bits(pdo.payload_bytes) * rate
            hb_cycles = prof.drive_producer_ms / 1000.0 / cycle
            frames += 1.0 / hb_cycles
            nom += frame_bits(1, worst_case=False) / hb_cycles
            wst += frame_bits(1) / hb_cycles
            master_hb = prof.master_producer_ms
        if master_hb:
            hb_cycles = master_hb / 1000.0 / cycle
            frames += 1.0 / hb_cycles
            nom += frame_bits(1, worst_case=False) / hb_cycles
            wst += frame_bits(1) / hb_cycles
        out.append(BusLoad(bus.name, bus.bitrate_bps, cycle, len(axes), frames, nom, wst))
    return out
