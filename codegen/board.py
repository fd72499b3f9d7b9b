"""A board in the loop: the firmware's controller with the interface of the float reference.

:class:`BoardController` turns measurements into the board's numbers
(layout.json), sends them over a :class:`hil.harness.Board` link and turns
the control frames back into real values, so the plant loop, trace, metrics
and plots of :mod:`codegen.simulate` run unchanged with the board in the loop.
"""

from __future__ import annotations

import numpy as np

from hil import protocol as proto
from hil.harness import Board, BoardError

from .contract import ExternalChannelState, ExternalDiagnostics
from .interface import from_c, input_values


class BoardController:
    """The board as a :class:`codegen.contract.StepController` (it does not report ê).

    Lockstep: every step sends the measurements and waits for the control.
    Realtime: the board steps on its own timer; every step sends the latest
    measurements, numbered for the board period after the last control seen
    (so the board judges their freshness), and takes the next control frame
    the board produces.
    """

    def __init__(self, board: Board, layout: dict, realtime: bool = False):
        self.board = board
        self.layout = layout
        self.realtime = realtime
        self.numeric = proto.Numeric.FIXED if layout["numeric"] == "fixed" else proto.Numeric.FLOAT
        self.channels = layout["channels"]
        self.freeze_adaptation = False
        self.reports_estimates = False
        self.diagnostics: list[proto.Diagnostics] = []
        self.deadline_misses = 0
        self.stale_frames = 0                # realtime: controls of ticks already past, dropped here
        self.stale_meas = 0                  # realtime: controls saying the board dropped a stale MEAS
        self.watchdog_safe_outputs = 0       # realtime: safe outputs after the board had stepped
        self._stepped = False                # realtime: a control the board stepped for has come
        self._tick = 0                       # realtime: the board period of the last control seen

    def _seen(self, ctrl_seq: int) -> None:
        """A realtime control came: its seq is START's plus its board period."""
        self._tick = (ctrl_seq - self.board.start_seq) & 0xFFFF

    def _states(self, u) -> list[ExternalChannelState]:
        return [ExternalChannelState(np.full(ch["n"], np.nan), float(u[c])) for c, ch in enumerate(self.channels)]

    def initial_state(self):
        return self._states(np.zeros(len(self.channels)))

    def step(self, state, y, refs, s_override=None):
        meas = proto.pack_meas(input_values(self.layout, y, refs), self.numeric)
        if self.realtime:
            late = [f for f in self.board.drain() if f.type == proto.CTRL]   # controls of ticks already past
            self.stale_frames += len(late)
            if late:
                self._seen(late[-1].seq)
            self.board.send_meas(meas, self._tick + 1)
            frame = self.board.receive((proto.CTRL,), None, self.board.timeout_s)
            if frame is None:
                self.board.stats.timeouts += 1
                raise BoardError(f"board on {self.board.url} is silent: no CTRL within {self.board.timeout_s:g} s")
            self._seen(frame.seq)
            u_raw, diag = proto.unpack_ctrl(frame.payload, len(self.channels), self.numeric)
        else:
            u_raw, diag = self.board.step(meas, len(self.channels), self.numeric)
        if not diag.faults & proto.Fault.WATCHDOG_SAFE_OUTPUT:
            self._stepped = True
        elif self._stepped:                   # (before the first MEAS the output is safe too: not counted)
            self.watchdog_safe_outputs += 1
        self.diagnostics.append(diag)
        if diag.faults & proto.Fault.DEADLINE_MISS:
            self.deadline_misses += 1
        if diag.faults & proto.Fault.STALE_MEAS:
            self.stale_meas += 1
        fixed = self.numeric == proto.Numeric.FIXED
        u = np.array([from_c(v, ch["u_frac"], fixed) for v, ch in zip(u_raw, self.channels)])
        return u, self._states(u), [ExternalDiagnostics() for _ in self.channels]
