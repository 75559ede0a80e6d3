"""The encoder IP on the board: PYNQ overlay, contiguous DMA buffers, the ap_ctrl_chain start
protocol, one frame in and the feature integers out, double-buffered.

Register 0x00 of the encoder's s_axilite `control` bundle (Vitis HLS block-level control):
bit 0 ap_start, 1 ap_done, 2 ap_idle, 3 ap_ready, 4 ap_continue, 7 auto_restart.  ap_start is
set by writing 1 (a 0 does nothing; the block clears it at ap_ready unless auto_restart is
set).  The driver writes ap_start | auto_restart (0x81) once: with ap_ctrl_chain and
auto_restart the block continues by itself from frame to frame (its ap_continue follows
auto_restart), so the pace is the streams' backpressure: a frame enters when the DMA's MM2S
offers it and leaves when S2MM has a buffer.  close() clears auto_restart (writes 0): the
block stops after the frame in flight.

A project whose weights load at start or stream from DDR (deploy.json "params") has two more
arguments in the same register file, laid out as Vitis HLS lays out a 64-bit m_axi offset and a
scalar: 0x10 params[31:0], 0x14 params[63:32], 0x1c mode.  The driver allocates the parameter
image (pbdcae_board/params.py) once, in contiguous memory, writes its physical address, and
runs the load protocol there described before the first frame.  The offsets come from the
.hwh's register list where PYNQ has one (params_1/params_2/mode), else the layout above.

A frame is height x width 32-bit pixel words, R in bits 7:0, G 15:8, B 23:16, sent as beats of
beat_pixels (deploy.json: 1, 2 or 4, the planner's choice) words, pixel k of a beat in bits
32k .. 32k+23 (the DMA's MM2S stream is 32 x beat_pixels bits wide and reads memory little-endian,
so the buffer's bytes are the same at every width: only its shape, its length and the check
against the .hwh's DMA change).  The kernel reads exactly H*W / beat_pixels beats (axis_to_pixels
static_asserts whole beats), so a frame that is not whole beats is refused, never padded.  The
DMA's MM2S length ends the stream with TLAST; the answer is `features` beats, each a
sign-extended 32-bit integer, the last with TLAST (the S2MM transfer ends there).
"""
from __future__ import annotations

import os
import time
import xml.etree.ElementTree as ET

import numpy as np

from . import params

AP_START, AP_DONE, AP_IDLE, AP_READY, AP_CONTINUE, AUTO_RESTART = 0x01, 0x02, 0x04, 0x08, 0x10, 0x80
# (pynq's DMA transfer() flushes the send buffer from the CPU caches itself)
CTRL = 0x00
PARAMS_LO, PARAMS_HI, MODE = 0x10, 0x14, 0x1c     # Vitis HLS's layout of `params` (64-bit) and `mode`
ENCODER_IP = "encoder"           # cell names of vivado/build_bd.tcl
DMA_IP = "dma"
ENCODER_VLNV = "xilinx.com:hls:pbdcae_encoder"
DEFAULT_TIMEOUT_S = 1.0          # a paper frame takes ~0.1-10 ms; a second means the stream is stuck
BEAT_PIXELS = (1, 2, 4)          # pixels per MM2S beat the generator offers (hls/plan.py BEAT_PIXELS)


class FpgaError(RuntimeError):
    """A board-side failure, one line naming the file, IP or channel."""


def beat_problem(beat_pixels, height: int, width: int) -> str | None:
    """Why a design's beat cannot carry this frame (one line), or None: the beat must be one the
    generator offers and the frame whole beats (the kernel reads exactly H*W / beat_pixels)."""
    if isinstance(beat_pixels, bool) or not isinstance(beat_pixels, int) or beat_pixels not in BEAT_PIXELS:
        return f"beat_pixels {beat_pixels!r}: expected one of {', '.join(map(str, BEAT_PIXELS))}"
    if (height * width) % beat_pixels:
        return (f"beat_pixels {beat_pixels}: the {height}x{width} frame's {height * width} pixels are not whole "
                f"beats (the encoder reads exactly pixels / beat_pixels beats)")
    return None


def pack_frame(frame: np.ndarray, out: np.ndarray | None = None, beat_pixels: int = 1) -> np.ndarray:
    """uint8 (H, W, 3) RGB -> uint32 (H*W / beat_pixels, beat_pixels): one row per MM2S beat, pixel
    k of a beat in its k-th 32-bit word (bits 32k .. 32k+23 of the beat), R | G << 8 | B << 16."""
    f = np.asarray(frame)
    if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3:
        raise FpgaError(f"frame: {f.dtype} {f.shape}, expected uint8 (H, W, 3) RGB")
    problem = beat_problem(beat_pixels, f.shape[0], f.shape[1])
    if problem:
        raise FpgaError(f"frame: {problem}")
    shape = (f.shape[0] * f.shape[1] // beat_pixels, beat_pixels)
    beats = out if out is not None else np.empty(shape, np.uint32)
    if beats.shape != shape or beats.dtype != np.uint32:
        raise FpgaError(f"frame buffer: {beats.dtype} {beats.shape}, expected uint32 {shape}")
    words = beats.reshape(-1)                       # a view: the buffer is C-contiguous
    flat = f.reshape(-1, 3).astype(np.uint32)
    np.bitwise_or(flat[:, 0], flat[:, 1] << 8, out=words)
    words |= flat[:, 2] << 16
    return beats


def unpack_frame(beats: np.ndarray, height: int, width: int) -> np.ndarray:
    """The inverse of pack_frame, at any beat width (what the encoder's axis_to_pixels reads)."""
    b = np.asarray(beats, np.uint32).reshape(height, width)
    return np.stack([(b & 0xFF), (b >> 8) & 0xFF, (b >> 16) & 0xFF], axis=2).astype(np.uint8)


def _wait(channel, what: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not channel.idle:
        if channel.error:
            raise FpgaError(f"DMA {what}: the engine reports an error (status bits 4-6)")
        if time.monotonic() > deadline:
            raise FpgaError(f"DMA {what}: no completion within {timeout_s:g} s (the encoder did not "
                            f"{'take the frame' if what == 'MM2S' else 'return its features (TLAST)'})")
        time.sleep(0)
    channel.wait()                   # returns at once now; invalidates the buffer, sets .transferred


class FpgaEncoder:
    """encoder.integers(frame) -> int32 (features,), the same integers as golden.run_encoder.

    overlay/allocate default to pynq.Overlay(bitstream) and pynq.allocate; tests pass a fake
    with the same interface (tests/fake_pynq.py)."""

    def __init__(self, bitstream: str, height: int, width: int, features: int, overlay=None, allocate=None,
                 timeout_s: float = DEFAULT_TIMEOUT_S, param_image: np.ndarray | None = None,
                 arch_id: str | None = None, beat_pixels: int = 1):
        """arch_id: deploy.json's; the .hwh beside the bitstream must carry it (check_arch).
        beat_pixels: deploy.json's (project.json's, the planner's choice); the .hwh's DMA must
        have a MM2S stream of 32 x beat_pixels bits where it lists one (check_beat)."""
        problem = beat_problem(beat_pixels, height, width)
        if problem:                              # before any overlay loads: the manifest is wrong
            raise FpgaError(f"deploy.json: {problem}")
        self.height, self.width, self.features, self.timeout_s = height, width, features, timeout_s
        self.beat_pixels = beat_pixels
        if arch_id is not None and os.path.isfile(_hwh(bitstream)):
            check_arch(_hwh(bitstream), arch_id)
        if overlay is None:
            overlay, allocate = self._load(bitstream)
        names = sorted(getattr(overlay, "ip_dict", {}) or {})
        for ip in (ENCODER_IP, DMA_IP):
            if ip not in names:
                raise FpgaError(f"{_hwh(bitstream)}: no IP named {ip!r} (found: {', '.join(names) or 'none'}); "
                                f"is this the bitstream of a pbdcae project?")
        vlnv = str(overlay.ip_dict[ENCODER_IP].get("type", ""))
        if not vlnv.startswith(ENCODER_VLNV):
            raise FpgaError(f"{_hwh(bitstream)}: IP 'encoder' is {vlnv!r}, expected {ENCODER_VLNV}")
        check_beat(overlay.ip_dict[DMA_IP], beat_pixels, _hwh(bitstream))
        self.overlay = overlay
        self.ip = getattr(overlay, ENCODER_IP)
        self.dma = getattr(overlay, DMA_IP)
        beats = height * width // beat_pixels
        self.inputs = [allocate(shape=(beats, beat_pixels), dtype=np.uint32) for _ in range(2)]
        self.outputs = [allocate(shape=(features,), dtype=np.int32) for _ in range(2)]
        self.pending: list[int] = []            # buffer slots in flight, oldest first
        self.slot = 0
        self.params = None
        if param_image is not None and np.asarray(param_image).size:
            self._load_params(np.asarray(param_image, np.uint64), overlay, allocate)
        self.ip.write(CTRL, AP_START | AUTO_RESTART)

    def _load_params(self, image: np.ndarray, overlay, allocate) -> None:
        """The load protocol (pbdcae_board/params.py): the image in one contiguous buffer, allocated
        once (streamed layers read it every frame); its address; mode = load; one run without
        auto-restart on an all-zero frame, whose answer is dropped; then mode = run."""
        regs = _register_offsets(overlay.ip_dict[ENCODER_IP])
        self.params = allocate(shape=(image.size,), dtype=np.uint64)
        self.params[:] = image
        flush = getattr(self.params, "flush", None)
        if flush:
            flush()
        addr = int(self.params.physical_address)
        self.ip.write(regs["params_lo"], addr & 0xFFFF_FFFF)
        self.ip.write(regs["params_hi"], addr >> 32)
        self.ip.write(regs["mode"], params.MODE_LOAD)
        self.ip.write(CTRL, AP_START)
        self.submit(np.zeros((self.height, self.width, 3), np.uint8))
        try:
            self.collect()
        except FpgaError as exc:
            raise FpgaError(f"loading the parameter image ({image.size:,} words): {exc}") from None
        self.ip.write(regs["mode"], params.MODE_RUN)
        self.ip.write(CTRL, AP_CONTINUE)           # ap_ctrl_chain holds ap_done until ap_continue

    @staticmethod
    def _load(bitstream: str):
        if not os.path.isfile(bitstream):
            raise FpgaError(f"{bitstream}: bitstream missing")
        if not os.path.isfile(_hwh(bitstream)):
            raise FpgaError(f"{_hwh(bitstream)}: hardware handoff missing (copy it beside the .bit)")
        try:
            import pynq
        except ImportError as exc:
            raise FpgaError(f"the fpga backend needs the pynq package on the board ({exc})") from None
        try:
            return pynq.Overlay(bitstream), pynq.allocate
        except Exception as exc:                 # pynq's own errors: no device, bad bitstream ...
            raise FpgaError(f"{bitstream}: pynq could not load the overlay ({type(exc).__name__}: {exc})") from None

    # ---------------------------------------------------------------- one frame
    def integers(self, frame: np.ndarray) -> np.ndarray:
        self.submit(frame)
        return self.collect()

    # ---------------------------------------------------------------- pipelined
    def submit(self, frame: np.ndarray) -> None:
        """Start frame n+1's transfer while frame n may still be in the fabric (two in flight at most)."""
        if len(self.pending) == 2:
            raise FpgaError("submit: two frames already in flight; collect() one first")
        f = np.asarray(frame)
        if f.shape != (self.height, self.width, 3):
            raise FpgaError(f"frame: shape {f.shape}, the encoder takes ({self.height}, {self.width}, 3)")
        k = self.slot
        self.slot ^= 1
        pack_frame(f, self.inputs[k], self.beat_pixels)
        if self.pending:                         # the channels take one transfer at a time
            _wait(self.dma.sendchannel, "MM2S", self.timeout_s)
        if not self.pending:
            self.dma.recvchannel.transfer(self.outputs[k])
        self.dma.sendchannel.transfer(self.inputs[k])
        self.pending.append(k)

    def collect(self) -> np.ndarray:
        """The oldest frame's integers."""
        if not self.pending:
            raise FpgaError("collect: no frame in flight")
        k = self.pending.pop(0)
        _wait(self.dma.recvchannel, "S2MM", self.timeout_s)
        if self.pending:                         # queue the next frame's answer buffer at once
            self.dma.recvchannel.transfer(self.outputs[self.pending[0]])
        return np.array(self.outputs[k], dtype=np.int32)

    def close(self) -> None:
        self.ip.write(CTRL, 0)                   # no auto-restart: the block stops after the frame in flight
        for b in self.inputs + self.outputs + ([self.params] if self.params is not None else []):
            free = getattr(b, "freebuffer", None)
            if free:
                free()


def _register_offsets(ip: dict) -> dict:
    """params_lo, params_hi and mode offsets: from the .hwh's registers (PYNQ's ip_dict) when it lists
    them, else Vitis HLS's layout (PARAMS_LO, PARAMS_HI, MODE)."""
    regs = ip.get("registers") or {}

    def at(*names, default):
        for n in names:
            if n in regs and isinstance(regs[n], dict) and "address_offset" in regs[n]:
                return int(regs[n]["address_offset"])
        return default
    return {"params_lo": at("params_1", "params", default=PARAMS_LO), "params_hi": at("params_2", default=PARAMS_HI),
            "mode": at("mode", default=MODE)}


def check_beat(dma: dict, beat_pixels: int, hwh: str) -> None:
    """The DMA cell's MM2S stream (PYNQ's ip_dict 'parameters', read from the .hwh) must be the
    32 x beat_pixels bits the encoder's pixels_in takes: a narrower or wider DMA would hand the
    encoder beats of another shape (wrong pixels, not an error).  A handoff that lists no
    parameters (an old PYNQ) is not checked."""
    par = dma.get("parameters") or {}
    width = par.get("c_m_axis_mm2s_tdata_width", par.get("C_M_AXIS_MM2S_TDATA_WIDTH"))
    if width is None:
        return
    try:
        bits = int(width)
    except (TypeError, ValueError):
        bits = None
    if bits != 32 * beat_pixels:
        raise FpgaError(f"{hwh}: the DMA's MM2S stream is {width} bits, but deploy.json's beat_pixels "
                        f"{beat_pixels} needs {32 * beat_pixels}: the overlay was built for another beat (deploy again)")


def check_arch(hwh: str, arch_id: str) -> None:
    """The pbdcae_arch constant of the block design (vivado/build_bd.tcl) is the bundle's arch id:
    the bundle's weights and thresholds are loaded into a fabric of its architecture and folding,
    never into another's (its answers would be wrong, not an error).  A handoff without the cell
    (a project before issue 27) is not checked."""
    try:
        root = ET.parse(hwh).getroot()
    except (ET.ParseError, OSError) as exc:
        raise FpgaError(f"{hwh}: not a readable hardware handoff ({exc})") from None
    for mod in root.iter("MODULE"):
        if mod.get("INSTANCE") != "pbdcae_arch":
            continue
        got = next((p.get("VALUE") for p in mod.iter("PARAMETER") if p.get("NAME") == "CONST_VAL"), None)
        try:
            same = int(str(got), 16) == int(str(arch_id), 16)
        except ValueError:
            same = False
        if not same:
            raise FpgaError(f"{hwh}: pbdcae_arch {got}, but deploy.json's arch id is {arch_id}: the overlay was "
                            f"built for another architecture or folding (deploy again)")


def _hwh(bitstream: str) -> str:
    return os.path.splitext(bitstream)[0] + ".hwh"
