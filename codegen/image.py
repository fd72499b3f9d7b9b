"""The learned-parameter image: every adaptive quantity of a design as one checksummed byte string.

A board exports its consequents and bounds (PARAM_READ), a host writes them
back (PARAM_WRITE, PARAM_COMMIT): docs/protocol.md. The image is the header
``"IT3L" | version | numeric mode | design hash (u32) | data length (u16)``,
then each parameter (fixed point: the int32 high word and the uint16 low word
of its accumulator, 6 bytes; float: 4 bytes; double, the compiled simulation engine's: 8), little-endian, in the order of
:attr:`ImageLayout.accs`, then CRC-16/CCITT-FALSE over all of it. The design
hash ties an image to the parameters, formats and boxes it was made for.
"""

from __future__ import annotations

import binascii
import json
from dataclasses import dataclass

from .ir import AccPlan, Plan

MAGIC = b"IT3L"
VERSION = 1
NUMERIC_CODES = {"fixed": 0, "float": 1, "double": 2}     # the header's numeric mode byte
CRC_BYTES = 2


@dataclass(frozen=True)
class ImageLayout:
    accs: tuple[AccPlan, ...]       # every adaptive quantity, in the order of the state's parameter arrays and the image
    param_bytes: int
    design_hash: int
    header: tuple[int, ...]

    @property
    def offsets(self) -> dict[str, int]:
        """Index of each accumulator's first parameter in param_hi / param_lo."""
        starts = [0]
        for a in self.accs:
            starts.append(starts[-1] + a.count)
        return {a.name: start for a, start in zip(self.accs, starts)}

    @property
    def n_params(self) -> int:
        return sum(a.count for a in self.accs)

    @property
    def header_bytes(self) -> int:
        return len(self.header)

    @property
    def data_bytes(self) -> int:
        return self.param_bytes * self.n_params

    @property
    def total_bytes(self) -> int:
        return self.header_bytes + self.data_bytes + CRC_BYTES


def image_layout(plan: Plan) -> ImageLayout:
    """Per channel: the consequents of its FLSs (a, then b), then Ĵa, Ĵb, δ̂."""
    accs = tuple(acc for ch in plan.channels
                 for acc in [f.theta for f in ch.fls] + [ch.accs[name] for name in ("Ja", "Jb", "delta")])
    key = json.dumps([plan.numeric, [(a.name, a.count, a.frac, a.low, a.high) for a in accs]])
    design_hash = binascii.crc32(key.encode())
    param_bytes = {"fixed": 6, "float": 4, "double": 8}[plan.numeric]
    data_bytes = param_bytes * sum(a.count for a in accs)
    header = (tuple(MAGIC) + (VERSION, NUMERIC_CODES[plan.numeric]) + tuple(design_hash.to_bytes(4, "little"))
              + tuple(data_bytes.to_bytes(2, "little")))
    return ImageLayout(accs, param_bytes, design_hash, header)
