"""The RPDOs of one CiA 402 drive: their encoding and their rates.

An :class:`RpdoSender` belongs to one :class:`~hobsync.drivers.cia402.drive.Cia402Drive`
and runs in the engine's thread (the bus's ``end_cycle``):

* an RPDO with ``send = "cycle"`` goes out every cycle;
* one with ``send = "on_change"`` in the cycle its encoded content differs from the last
  frame sent, and otherwise again after ``refresh_cycles`` cycles (so a lost frame heals
  within that time).
"""

from __future__ import annotations

from canopen.pdo.base import PdoMap

from .profile import PdoSpec
from .transport import PdoCodec


class RpdoSender:
    """Encodes and sends the mapped RPDOs of one drive.  See the module docstring."""

    def __init__(self) -> None:
        self._rpdos: list[tuple[PdoSpec, PdoMap, PdoCodec]] = []
        self._sent: dict[int, tuple[bytes, int]] = {}  #: on_change RPDO -> (payload, sync_seq sent)
        self.frames_sent = 0

    def set_maps(self, specs: tuple[PdoSpec, ...], maps: list[PdoMap]) -> None:
        """The mapped RPDOs (after the mapping was read back at configure)."""
        self._rpdos = [(spec, m, PdoCodec(m)) for spec, m in zip(specs, maps, strict=True)]
        self._sent = {}

    def transmit(self, values: dict[int, int], sync_seq: int) -> None:
        """Encode ``values`` (object index -> value) into every RPDO and send the ones due
        before SYNC number ``sync_seq + 1``."""
        for spec, m, codec in self._rpdos:
            codec.encode(values)
            if spec.on_change:
                payload = bytes(m.data)
                last = self._sent.get(spec.number)
                if last is not None and last[0] == payload and sync_seq - last[1] < spec.refresh_cycles:
                    continue
                self._sent[spec.number] = (payload, sync_seq)
            m.transmit()
            self.frames_sent += 1
