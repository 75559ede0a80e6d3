"""The two files of an overlay, checked before `deploy` copies them: the bitstream (`.bit`, as
Vivado's write_bitstream writes it) and the hardware handoff (`.hwh`).

A `.bit` file is a header of tagged fields -- the 13-byte preamble, then `a` (design name),
`b` (part), `c` (date), `d` (time), each a 2-byte big-endian length and its bytes -- and `e`: a
4-byte length and that many bytes of configuration data.  An empty file, one without the
preamble, one whose `e` length is not what follows (truncated by a copy), or one built for
another part, is refused naming the file and the field: PYNQ would otherwise fail on the board,
or load half a fabric.

A `.hwh` of this tool's block design carries two constants (vivado/build_bd.tcl): `pbdcae_id`
(the bundle the bitstream was built from) and `pbdcae_arch` (its architecture and folding).
When project.json has an arch id, the handoff must carry the same one: a cell that is missing
is refused like one that differs."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..common.errors import PbdcaeError

BIT_PREAMBLE = bytes.fromhex("00090ff00ff00ff00ff0000001")
HEADER_FIELDS = ((b"a", "design name"), (b"b", "part"), (b"c", "date"), (b"d", "time"))
REBUILD = "re-run make bitstream, or copy the file again"


def _field(data: bytes, pos: int, key: bytes, what: str, path: Path) -> tuple[str, int]:
    if data[pos:pos + 1] != key or pos + 3 > len(data):
        raise PbdcaeError(f"{path}: header field {key.decode()} ({what}) missing at byte {pos} "
                          f"(expected a Vivado .bit file; {REBUILD})")
    n = int.from_bytes(data[pos + 1:pos + 3], "big")
    if pos + 3 + n > len(data):
        raise PbdcaeError(f"{path}: header field {key.decode()} ({what}) runs past the end of the file "
                          f"(truncated; {REBUILD})")
    return data[pos + 3:pos + 3 + n].rstrip(b"\0").decode("latin-1"), pos + 3 + n


def _device(part: str) -> str:
    """A part without 'xc' and dashes, as 7-series .bit headers spell it ('7z020clg400'); the
    project's device name (before its first dash) is then a prefix of the header's part."""
    p = part.lower()
    return (p[2:] if p.startswith("xc") else p).replace("-", "")


def check_bitstream(path: Path, part: str | None = None) -> dict:
    """The header fields of a .bit file, checked; raises PbdcaeError naming the file and field."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise PbdcaeError(f"{path}: cannot read the bitstream ({exc.strerror or exc})") from None
    if not data:
        raise PbdcaeError(f"{path}: empty (0 bytes; expected a Vivado bitstream: {REBUILD})")
    if not data.startswith(BIT_PREAMBLE):
        raise PbdcaeError(f"{path}: no .bit preamble in its first {len(BIT_PREAMBLE)} bytes "
                          f"(expected a bitstream from Vivado's write_bitstream; {REBUILD})")
    pos, fields = len(BIT_PREAMBLE), {}
    for key, what in HEADER_FIELDS:
        fields[what], pos = _field(data, pos, key, what, path)
    if data[pos:pos + 1] != b"e" or pos + 5 > len(data):
        raise PbdcaeError(f"{path}: header field e (configuration data) missing at byte {pos} (truncated; {REBUILD})")
    length, held = int.from_bytes(data[pos + 1:pos + 5], "big"), len(data) - pos - 5
    if length == 0 or held != length:
        raise PbdcaeError(f"{path}: header field e (configuration data) says {length} bytes, the file holds "
                          f"{held} after the header (expected them equal: truncated or padded; {REBUILD})")
    if part and not _device(fields["part"]).startswith(_device(part.split("-")[0])):
        raise PbdcaeError(f"{path}: header field b (part) is {fields['part']!r}, but the project's part is "
                          f"{part} (a bitstream for another device)")
    return fields


def hwh_constant(hwh: Path, instance: str) -> str | None:
    """CONST_VAL of the xlconstant cell `instance` in a hardware handoff, or None."""
    try:
        root = ET.parse(hwh).getroot()
    except (ET.ParseError, OSError) as exc:
        raise PbdcaeError(f"{hwh}: not a readable hardware handoff ({exc})") from None
    for mod in root.iter("MODULE"):
        if mod.get("INSTANCE") == instance:
            for par in mod.iter("PARAMETER"):
                if par.get("NAME") == "CONST_VAL":
                    return par.get("VALUE")
    return None


def same_id(a, b) -> bool:
    try:
        return int(a, 16) == int(b, 16)
    except (TypeError, ValueError):
        return False


def check_hwh(hwh: Path, *, project_id: str | None, arch_id: str | None, whose: str) -> None:
    """The handoff is this tool's block design (an `encoder` IP) and carries the ids it must:
    pbdcae_id = project_id (None: not checked, a reused overlay is another project's), and
    pbdcae_arch = arch_id whenever the project has one. `whose` says where the ids come from."""
    if not _has_encoder(hwh):
        raise PbdcaeError(f"{hwh}: no pbdcae_encoder IP named 'encoder' (not this tool's block design)")
    if project_id is not None:
        got = hwh_constant(hwh, "pbdcae_id")
        if not same_id(got, project_id):
            raise PbdcaeError(f"{hwh}: pbdcae_id {got or 'missing'}, {whose} project id is {project_id} "
                              f"(a bitstream from another project or export: re-run make bitstream)")
    if arch_id is not None:
        got = hwh_constant(hwh, "pbdcae_arch")
        if not same_id(got, arch_id):
            raise PbdcaeError(f"{hwh}: pbdcae_arch {got or 'missing'}, but {whose} arch id is {arch_id} "
                              f"(expected the block design's pbdcae_arch cell to hold it: the overlay was "
                              f"replaced or built by another version; re-run make bitstream or deploy it again)")


def _has_encoder(hwh: Path) -> bool:
    try:
        root = ET.parse(hwh).getroot()
    except (ET.ParseError, OSError) as exc:
        raise PbdcaeError(f"{hwh}: not a readable hardware handoff ({exc})") from None
    return any(m.get("INSTANCE") == "encoder" and "pbdcae_encoder" in (m.get("MODTYPE") or m.get("VLNV") or "")
               for m in root.iter("MODULE"))
