"""The `#pragma HLS` options Vitis HLS accepts, per pragma and per object, and the check every
generated source passes before it is written (hls.render).  g++ ignores pragmas, so a value Vitis
would reject or silently misread (a FIFO bound to a ROM, a partition without its factor) shows in
no C-sim; this table is where it is caught.

Sources: UG1399 (Vitis HLS User Guide, 2022.1-2024.2), the pages "pragma HLS bind_storage" (types
fifo, ram_1p, ram_1wnr, ram_2p, ram_s2p, ram_t2p, rom_1p, rom_2p, rom_np; implementations and their
latency range), "config_storage" (a FIFO's implementations: auto, bram, lutram, uram, memory, srl,
and autosrl in config_storage), "pragma HLS interface", "pragma HLS array_partition", "pragma HLS
stream", "pragma HLS pipeline", "pragma HLS dependence", "pragma HLS unroll", "pragma HLS inline",
"pragma HLS dataflow".  Where UG1399 lists more than the generator emits (ECC memories, the
ap_memory and bram interface modes' storage options) the table leaves it out: a value outside it is
refused even where Vitis might take it, never the reverse.  numpy-free, no imports of the plan."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from ..common.errors import PbdcaeError

# BIND_STORAGE: implementations per storage type, and the latency each allows (UG1399's table of
# supported implementations: memories 1..3 cycles; a FIFO takes no latency).  A ROM in UltraRAM is
# absent: UltraRAM has no initial contents from the bitstream.  A true dual-port RAM has no LUTRAM form.
MEMORY_LATENCY = (1, 3)
STORAGE_IMPLS: dict[str, tuple[str, ...]] = {
    "fifo": ("auto", "bram", "lutram", "uram", "memory", "srl", "autosrl"),
    "ram_1p": ("auto", "bram", "lutram", "uram"),
    "ram_1wnr": ("auto", "bram", "lutram", "uram"),
    "ram_2p": ("auto", "bram", "lutram", "uram"),
    "ram_s2p": ("auto", "bram", "lutram", "uram"),
    "ram_t2p": ("auto", "bram", "uram"),
    "rom_1p": ("auto", "bram", "lutram"),
    "rom_2p": ("auto", "bram", "lutram"),
    "rom_np": ("bram", "lutram"),
}
STREAM_OBJECT, ARRAY_OBJECT = "stream", "array"


def _int(low: int, high: int | None = None):
    def check(v: str) -> bool:
        return bool(re.fullmatch(r"\d+", v)) and int(v) >= low and (high is None or int(v) <= high)
    check.expected = f"an integer >= {low}" if high is None else f"an integer in {low}..{high}"
    return check


def _one_of(*values: str):
    def check(v: str) -> bool:
        return v.lower() in values
    check.expected = "one of " + ", ".join(values)
    return check


def _name(v: str) -> bool:
    return bool(re.fullmatch(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*", v))


_name.expected = "a C++ variable (member access with '.')"


@dataclass(frozen=True)
class Spec:
    """What one pragma (or one INTERFACE mode) takes: option=value checks, bare flags, required options."""
    options: dict = field(default_factory=dict)
    flags: tuple[str, ...] = ()
    required: tuple[str, ...] = ()


BURST = _int(1, 256)          # AXI4's longest burst: 256 beats
PRAGMAS: dict[str, Spec] = {
    "PIPELINE": Spec({"ii": _int(1), "style": _one_of("stp", "frp", "flp")}, ("off", "rewind")),
    "UNROLL": Spec({"factor": _int(1)}, ("region", "skip_exit_check", "off")),
    "INLINE": Spec({}, ("off", "recursive")),
    "DATAFLOW": Spec({}, ("disable_start_propagation",)),
    "STREAM": Spec({"variable": _name, "depth": _int(1), "type": _one_of("fifo", "pipo", "shared", "unsync")},
                   ("off",), ("variable",)),
    "ARRAY_PARTITION": Spec({"variable": _name, "type": _one_of("complete", "cyclic", "block"),
                             "factor": _int(1), "dim": _int(0)}, ("complete", "cyclic", "block", "off"),
                            ("variable",)),
    "DEPENDENCE": Spec({"variable": _name, "class": _one_of("array", "pointer"), "type": _one_of("intra", "inter"),
                        "direction": _one_of("raw", "war", "waw"), "distance": _int(1),
                        "dependent": _one_of("true", "false")},
                       ("array", "pointer", "intra", "inter", "raw", "war", "waw", "true", "false")),
    "BIND_STORAGE": Spec({"variable": _name, "type": _one_of(*STORAGE_IMPLS), "impl": _name, "latency": _int(1)},
                         (), ("variable", "type")),
    "INTERFACE": Spec({"mode": _name, "port": _name}, (), ("port",)),
}
# INTERFACE, per mode: the options each takes (UG1399 "pragma HLS interface")
INTERFACE_MODES: dict[str, Spec] = {
    "axis": Spec({"port": _name, "register_mode": _one_of("both", "forward", "reverse", "off"), "depth": _int(1),
                  "name": _name}, ("register",), ("port",)),
    "m_axi": Spec({"port": _name, "bundle": _name, "offset": _one_of("off", "direct", "slave"), "depth": _int(1),
                   "latency": _int(0), "max_read_burst_length": BURST, "max_write_burst_length": BURST,
                   "num_read_outstanding": _int(1), "num_write_outstanding": _int(1),
                   "max_widen_bitwidth": _int(8, 1024), "name": _name, "channel": _int(0)}, (), ("port",)),
    "s_axilite": Spec({"port": _name, "bundle": _name, "offset": _int(0), "clock": _name, "name": _name},
                      (), ("port",)),
    **{m: Spec({"port": _one_of("return"), "bundle": _name}, (), ("port",))
       for m in ("ap_ctrl_chain", "ap_ctrl_hs", "ap_ctrl_none")},
    **{m: Spec({"port": _name, "name": _name}, ("register",), ("port",))
       for m in ("ap_none", "ap_vld", "ap_ack", "ap_hs", "ap_ovld", "ap_fifo")},
}
STREAM_MODES = ("axis", "ap_fifo")           # modes whose port is an hls::stream
# the object each variable-taking pragma applies to (None: either)
OBJECT_OF = {"STREAM": STREAM_OBJECT, "ARRAY_PARTITION": ARRAY_OBJECT, "DEPENDENCE": None}


@dataclass(frozen=True)
class Pragma:
    name: str                  # upper case: BIND_STORAGE, PIPELINE, ...
    options: dict              # lower-case keys, values as written
    flags: tuple[str, ...]     # bare words, lower case
    line: int = 0


PRAGMA_LINE = re.compile(r"^\s*#\s*pragma\s+HLS\s+(.*)$", re.IGNORECASE)
STREAM_DECL = re.compile(r"hls::stream<.*?>\s*&?\s*(\w+)\s*[(;,)\[]")


def parse(text: str, line: int = 0) -> Pragma:
    """`BIND_STORAGE variable=x type=fifo impl=srl` (the text after `#pragma HLS`) as a Pragma."""
    words = text.split()
    if not words:
        raise ValueError("an empty #pragma HLS")
    options, flags = {}, []
    for w in words[1:]:
        key, eq, value = w.partition("=")
        if eq:
            options[key.lower()] = value
        else:
            flags.append(w.lower())
    return Pragma(words[0].upper(), options, tuple(flags), line)


def pragmas_of(source: str) -> list[Pragma]:
    """Every `#pragma HLS` line of a C++ source, with its line number."""
    out = []
    for k, text in enumerate(source.splitlines(), 1):
        m = PRAGMA_LINE.match(text)
        if m:
            out.append(parse(m.group(1), k))
    return out


def streams_of(source: str) -> set[str]:
    """Names declared as hls::stream (locals, arguments) in a C++ source."""
    return set(STREAM_DECL.findall(source))


def _check_spec(p: Pragma, spec: Spec, what: str) -> list[str]:
    problems = []
    for key, value in p.options.items():
        check = spec.options.get(key)
        if check is None:
            problems.append(f"{what}: option {key}= is not one UG1399 lists (takes: {', '.join(spec.options) or 'none'})")
        elif not check(value):
            problems.append(f"{what}: {key}={value}: expected {check.expected}")
    for f in p.flags:
        if f not in spec.flags:
            problems.append(f"{what}: {f!r} is not one of its flags ({', '.join(spec.flags) or 'none'})")
    for key in spec.required:
        if key not in p.options:
            problems.append(f"{what}: {key}= missing")
    return problems


def _bind_storage(p: Pragma, streams: set[str]) -> list[str]:
    kind, impl = p.options.get("type", "").lower(), p.options.get("impl", "").lower()
    if kind not in STORAGE_IMPLS:
        return []                           # reported by the option check
    problems = []
    if impl and impl not in STORAGE_IMPLS[kind]:
        problems.append(f"BIND_STORAGE type={kind}: impl={impl}: expected one of {', '.join(STORAGE_IMPLS[kind])}")
    if "latency" in p.options:
        low, high = MEMORY_LATENCY
        if kind == "fifo":
            problems.append("BIND_STORAGE type=fifo: latency= applies to memories only")
        elif not low <= int(p.options["latency"] or 0) <= high:
            problems.append(f"BIND_STORAGE type={kind} impl={impl}: latency={p.options['latency']}: "
                            f"expected {low}..{high}")
    var = p.options.get("variable", "").split(".")[0]
    if (kind == "fifo") != (var in streams):
        problems.append(f"BIND_STORAGE variable={p.options.get('variable')} type={kind}: "
                        + ("a FIFO type on an array" if kind == "fifo" else "a memory type on an hls::stream"))
    return problems


def _interface(p: Pragma, streams: set[str]) -> list[str]:
    mode = p.options.get("mode", p.flags[0] if p.flags else "").lower()
    spec = INTERFACE_MODES.get(mode)
    if spec is None:
        return [f"INTERFACE: mode {mode or '(none)'!r}: expected one of {', '.join(INTERFACE_MODES)}"]
    rest = Pragma(p.name, {k: v for k, v in p.options.items() if k != "mode"},
                  p.flags[1:] if "mode" not in p.options else p.flags, p.line)
    problems = _check_spec(rest, spec, f"INTERFACE {mode}")
    port = p.options.get("port", "")
    if mode in STREAM_MODES and port not in streams:
        problems.append(f"INTERFACE {mode} port={port}: not an hls::stream")
    return problems


def check(p: Pragma, streams: set[str]) -> list[str]:
    """What is wrong with one pragma (empty: nothing); `streams` are the source's hls::stream names."""
    spec = PRAGMAS.get(p.name)
    if spec is None:
        return [f"{p.name}: not a pragma the generator emits (known: {', '.join(PRAGMAS)})"]
    if p.name == "INTERFACE":
        return _interface(p, streams)
    problems = _check_spec(p, spec, p.name)
    if p.name == "BIND_STORAGE":
        problems += _bind_storage(p, streams)
    if p.name == "ARRAY_PARTITION":
        kinds = [f for f in p.flags if f in ("complete", "cyclic", "block")] + \
            ([p.options["type"].lower()] if "type" in p.options else [])
        if len(kinds) != 1:
            problems.append(f"ARRAY_PARTITION: one partition type (complete, cyclic or block), not {kinds or 'none'}")
        elif (kinds[0] == "complete") == ("factor" in p.options):
            problems.append(f"ARRAY_PARTITION {kinds[0]}: factor= " +
                            ("applies to cyclic and block only" if kinds[0] == "complete" else "missing"))
    want = OBJECT_OF.get(p.name)
    var = p.options.get("variable", "").split(".")[0]
    if want is not None and var and (var in streams) != (want == STREAM_OBJECT):
        problems.append(f"{p.name} variable={var}: applies to {'an hls::stream' if want == STREAM_OBJECT else 'an array'}")
    return problems


def check_source(source: str, where: str) -> int:
    """Checks every `#pragma HLS` of a generated source against the table; the first problem is one
    PbdcaeError line naming the file, the line and what was expected.  Returns how many it checked."""
    streams = streams_of(source)
    found = pragmas_of(source)
    for p in found:
        problems = check(p, streams)
        if problems:
            raise PbdcaeError(f"{where}:{p.line}: #pragma HLS {problems[0]} (UG1399; hls/pragmas.py)")
    return len(found)
