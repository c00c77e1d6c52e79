"""LowCmd_ / LowState_ in DDS's wire encoding (XCDR1, plain CDR), with `struct` instead of the
cyclonedds binding's generic Python serializer (1.7 ms per LowState; this ~0.1 ms: the
simulated robot publishes 250 of them a second beside the physics).

CDR aligns each primitive to its own size, counted from the end of the 4-byte encapsulation
header, and pads nothing at the end of a nested struct (C does): the layout is the C struct's
field sequence with its padding recomputed that way. tests/test_deploy_dds.py checks these
bytes against the binding's own serializer both ways.
"""

from __future__ import annotations

import re
import struct

from dbhl.deploy.messages import LOW_CMD, LOW_STATE, LowCmd, LowState
from dbhl.errors import DbhlError

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: plain CDR, little endian, no options
CDR_BE = b"\x00\x00\x00\x00"


def cdr_format(c_format: str) -> str:
    """The CDR layout (no byte order) of a C struct format: same fields, CDR's padding."""
    out, offset = [], 0
    for count, code in re.findall(r"(\d*)([a-zA-Z?])", c_format.lstrip("<>=!@")):
        if code == "x":
            continue  # C's padding; CDR's is recomputed below
        n = int(count or 1)
        size = struct.calcsize(code)
        pad = -offset % size
        if pad:
            out.append(f"{pad}x")
        out.append(f"{n}{code}" if n > 1 else code)
        offset += pad + n * size
    return "".join(out)


_CMD = {o: struct.Struct(o + cdr_format(LOW_CMD)) for o in "<>"}
_STATE = {o: struct.Struct(o + cdr_format(LOW_STATE)) for o in "<>"}


def _pad4(data: bytes) -> bytes:
    return data + bytes(-len(data) % 4)


def encode_cmd(cmd: LowCmd) -> bytes:
    return _pad4(CDR_LE + _CMD["<"].pack(*cmd.values()))


def encode_state(st: LowState) -> bytes:
    return _pad4(CDR_LE + _STATE["<"].pack(*st.values()))


def _order(data: bytes) -> str | None:
    """'<' or '>' for plain CDR (XCDR1) data, None for any other encoding."""
    head = bytes(data[:4])
    return "<" if head == CDR_LE else ">" if head == CDR_BE else None


def decode_cmd(data: bytes) -> LowCmd:
    return LowCmd.from_values(_decode(_CMD, data, "LowCmd_"))


def decode_state(data: bytes) -> LowState:
    return LowState.from_values(_decode(_STATE, data, "LowState_"))


def is_plain_cdr(data: bytes) -> bool:
    return _order(data) is not None


def _decode(layouts: dict[str, struct.Struct], data: bytes, name: str) -> tuple:
    order = _order(data)
    layout = layouts.get(order or "")
    if layout is None or len(data) - 4 < layout.size:
        raise DbhlError(f"{name}: {len(data)} bytes with header {bytes(data[:4]).hex()}; "
                        f"expected plain CDR of {layout.size if layout else '?'} bytes")
    return layout.unpack_from(data, 4)
