"""Node guarding and life guarding of a CANopen slave (CiA 301 §7.2.8.3.2), as pure logic.

Node guarding: the master sends a remote frame on 0x700 + node id; the slave answers each
with one byte, its NMT state in bits 0-6 (:data:`NMT_STATE_CODES`) and in bit 7 a toggle
that is 0 in the first answer after boot-up or reset communication and alternates from
then on, so that the master sees a lost or repeated answer.

Life guarding: the slave watches the master through the same requests. With the guard
time 0x100C [ms] and the life time factor 0x100D both non-zero, the first request arms it;
when no request follows within the node life time 0x100C × 0x100D, the slave raises a life
guard event (its owner sends EMCY 0x8130 and reacts as to a lost heartbeat), and the next
request clears it.

No CAN and no clock here: the emulated drive passes the time of each request and of each
check, so the rules are testable on their own.
"""

from __future__ import annotations

from dataclasses import dataclass

from omniball_common import cia301
from omniball_sim.firmware.nmt_protocol import OPERATIONAL, PRE_OPERATIONAL, STOPPED

#: NMT state bits 0-6 of a guarding answer (CiA 301 Table 49), by canopen's state names.
NMT_STATE_CODES = {STOPPED: cia301.NMT_STOPPED, OPERATIONAL: cia301.NMT_OPERATIONAL,
                   PRE_OPERATIONAL: cia301.NMT_PRE_OPERATIONAL}
MILLISECONDS = 1000.0


@dataclass
class NodeGuarding:
    """The guarding state of one slave between two boots (or resets of communication)."""

    #: 0x100C [s]; 0 disables life guarding.
    guard_time: float = 0.0
    #: 0x100D; 0 disables life guarding.
    life_time_factor: int = 0
    #: A life guard event is active (raised and not yet cleared by a request).
    lost: bool = False
    _toggle: int = 0
    #: When the last request arrived while life guarding was configured; None: not armed.
    _last_request: float | None = None

    @property
    def life_time(self) -> float:
        """The node life time [s]: guard time × life time factor (0: life guarding off)."""
        return self.guard_time * self.life_time_factor

    def configure(self, guard_time_ms: int, life_time_factor: int) -> None:
        """Take new 0x100C [ms] and 0x100D.

        An armed watch keeps its last request and counts the new life time from it; a zero in
        either disarms it until the next request.
        """
        self.guard_time = guard_time_ms / MILLISECONDS
        self.life_time_factor = life_time_factor
        if self.life_time == 0.0:
            self._last_request = None

    def answer(self, nmt_state: str, now: float) -> int:
        """Return the answer byte to a guard request at ``now``.

        The request arms life guarding (when configured) and clears a life guard event.
        """
        response = NMT_STATE_CODES[nmt_state] | self._toggle
        self._toggle ^= cia301.GUARD_TOGGLE_BIT
        if self.life_time > 0.0:
            self._last_request = now
        self.lost = False
        return response

    def check(self, now: float) -> bool:
        """Return True once when the node life time has passed since the last request."""
        if self.lost or self._last_request is None or \
                now - self._last_request <= self.life_time:
            return False
        self.lost = True
        return True

    def skip_unobserved(self, seconds: float, now: float) -> None:
        """Skip ``seconds`` up to ``now``, when the slave did not run: that time does not count."""
        if self._last_request is not None:
            self._last_request = min(now, self._last_request + seconds)
