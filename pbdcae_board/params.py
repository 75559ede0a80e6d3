"""The parameter image: the weights a bitstream does not hold as constants, in the DDR buffer its
read_params process reads (weight_storage.h: read_weight_words, ParamReader), and the load protocol that
puts them on chip.  numpy only: the board's driver builds the image from the deployed bundle,
the generator from the same function for the C-sim, so both hand the fabric the same words.

Layout: for each layer of the layout in order, its NF x SF weight words, word index nf * SF + sf;
word bit pe * SIMD + j is the weight of output channel nf * PE + pe, input lane sf * SIMD + j
(1 = +1).  The words are packed densely, lowest bits first: word i is bits [i * B, i * B + B) of
the entry (B = PE * SIMD), which is ceil(NF * SF * B / 64) little-endian 64-bit words, the last
zero-padded: a streamed layer moves its payload rounded up to one beat a frame, not a beat or
more per word.

The layout (deploy.json / project.json "params"): [{"layer", "pe", "simd", "storage", "offset",
"words"}], offset and words in 64-bit words; storage 'ram' or 'uram' (loaded once, in the load
run) or 'ddr' (read again every frame).

After every weight entry, one entry per layer whose thresholds are loaded too (a layer's
thresholds live where its weights do: every threshold layer not in ROM), {"layer", "kind":
"thresholds", "bits", "domain", "offset", "words"}: one 64-bit word per output channel, in
channel order, the threshold in its low `bits` bits as two's complement (bits = the layer's
accumulator width; above them zero).  domain 'popcount': binary lanes compare popcount(XNOR) >=
ceil((T + fan_in) / 2) for the +-1 threshold T of the bundle; 'sum': pixel lanes compare the
signed sum against T itself.  One threshold a word keeps the words narrow whatever the folding
(fc1 of the paper at PE 512 would need 7,168-bit words) and costs nothing that matters: a load
run reads them once.  Loaded once, in the load run, whatever the weights' storage.  An entry
without "kind" is weights.

Load protocol (registers of the encoder's s_axilite `control` bundle, as Vitis HLS lays out
the arguments `params` (a 64-bit m_axi offset) and `mode` after the control registers):
  0x10 params[31:0], 0x14 params[63:32], 0x1c mode (MODE_LOAD 1, MODE_RUN 0).
The driver writes the image's physical address, mode = 1, and starts the block once without
auto-restart (0x01); the run loads every 'ram'/'uram' layer and every thresholds entry and then encodes one frame (the
driver sends an all-zero frame and drops its answer); after ap_done it writes mode = 0 and
starts with auto-restart (0x81).  'ddr' layers are read in every run, load or not.
"""
from __future__ import annotations

import numpy as np

BEAT_BITS = 64
MODE_RUN, MODE_LOAD = 0, 1
LOADED = ("ram", "uram")


def packed_words(words: int, bits: int) -> int:
    """64-bit image words of `words` weight words of `bits` bits, packed densely."""
    return -(-words * bits // BEAT_BITS)


def weight_words(weights: np.ndarray, pe: int, simd: int) -> np.ndarray:
    """One layer's image words as uint64 (packed_words(NF * SF, PE * SIMD),), from its (out
    channels, fan-in) +-1 weights: the NF * SF words of PE * SIMD bits, packed densely."""
    w = np.asarray(weights) > 0
    h, fan_in = w.shape
    if h % pe or fan_in % simd:
        raise ValueError(f"PE={pe} / SIMD={simd} do not divide the {h} x {fan_in} weights")
    nf, sf = h // pe, fan_in // simd
    bits = w.reshape(nf, pe, sf, simd).transpose(0, 2, 1, 3).reshape(-1)      # word after word
    padded = np.zeros(packed_words(nf * sf, pe * simd) * BEAT_BITS, dtype=bool)
    padded[:bits.size] = bits
    return np.packbits(padded, bitorder="little").view("<u8").astype(np.uint64)


def hw_thresholds(thresholds: np.ndarray, fan_in: int, domain: str) -> np.ndarray:
    """The bundle's +-1 thresholds in the domain the fabric compares in (int64)."""
    t = np.asarray(thresholds, np.int64)
    if domain == "popcount":
        return -((-(t + fan_in)) // 2)          # ceil((T + N) / 2): a >= T <=> popcount >= that
    if domain == "sum":
        return t
    raise ValueError(f"domain {domain!r}: expected popcount or sum")


def threshold_words(thresholds: np.ndarray, fan_in: int, bits: int, domain: str) -> np.ndarray:
    """One layer's threshold words as uint64 (out channels,): channel c's threshold in the compared
    domain, `bits`-bit two's complement in the low bits.  A threshold outside the accumulator's
    range (a hand-made bundle; the folding clamps its own) is refused, not wrapped."""
    t = hw_thresholds(thresholds, fan_in, domain)
    if t.ndim != 1:
        raise ValueError(f"thresholds of shape {t.shape}, expected one per output channel")
    lo, hi = (0, (1 << bits) - 1) if domain == "popcount" else (-(1 << (bits - 1)), (1 << (bits - 1)) - 1)
    bad = np.flatnonzero((t < lo) | (t > hi))
    if bad.size:
        raise ValueError(f"threshold of channel {int(bad[0])} is {int(t[bad[0]])} in the {domain} domain, "
                         f"outside the {bits}-bit accumulator's [{lo}, {hi}]")
    return (t & ((1 << bits) - 1)).astype(np.uint64)                    # two's complement


def layout(layers: list[tuple[str, int, int, int, int, str]],
           thresholds: list[tuple[str, int, int, str]] = ()) -> list[dict]:
    """[(name, out channels, fan-in, pe, simd, storage)] and the loaded thresholds [(name, out
    channels, bits, domain)] -> the layout entries with their offsets: weights, then thresholds."""
    out, at = [], 0
    for name, h, fan_in, pe, simd, storage in layers:
        n = packed_words((h // pe) * (fan_in // simd), pe * simd)
        out.append({"layer": name, "pe": pe, "simd": simd, "storage": storage, "offset": at, "words": n})
        at += n
    for name, h, bits, domain in thresholds:
        out.append({"layer": name, "kind": "thresholds", "bits": bits, "domain": domain, "offset": at, "words": h})
        at += h
    return out


def image(bundle, entries: list[dict]) -> np.ndarray:
    """The parameter image of a golden bundle for a layout (entries as layout() writes them)."""
    by_name = {lay.name: lay for lay in bundle.layers}
    total = sum(e["words"] for e in entries)
    out = np.zeros(total, np.uint64)
    for e in entries:
        lay = by_name.get(e["layer"])
        if lay is None or lay.weights is None:
            raise ValueError(f"params: the bundle has no conv/dense layer {e['layer']!r}")
        if e.get("kind", "weights") == "thresholds":
            if lay.thresholds is None:
                raise ValueError(f"params: layer {e['layer']} of the bundle has no thresholds (integer output)")
            bits = e["bits"]
            if not (isinstance(bits, int) and not isinstance(bits, bool) and 2 <= bits <= 62):
                raise ValueError(f"params: layer {e['layer']}: thresholds bits {bits!r}, expected 2..62 "
                                 f"(an accumulator width)")
            try:
                words = threshold_words(lay.thresholds, lay.weights.shape[1], bits, e["domain"])
            except ValueError as exc:
                raise ValueError(f"params: layer {e['layer']}: {exc}") from None
        else:
            words = weight_words(lay.weights, e["pe"], e["simd"])
        if words.size != e["words"]:
            raise ValueError(f"params: layer {e['layer']} makes {words.size} words, the layout says {e['words']}")
        out[e["offset"]:e["offset"] + words.size] = words
    return out
