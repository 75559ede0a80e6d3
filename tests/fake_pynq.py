"""A stand-in for a PYNQ board with the pbdcae overlay loaded: the interface of pynq 4.0.0
(allocate -> buffer with physical_address/flush/invalidate; Overlay.ip_dict and IP attributes;
DefaultIP.read/write; AxiDMA sendchannel/recvchannel with transfer(array, start=0, nbytes=0),
wait(), idle, running, error, transferred), with the fabric behind it being the project's
C-sim: a frame is run when the encoder is started and both DMA channels hold a transfer.

The DMA's MM2S is `beat_pixels` x 32 bits wide, as vivado/build_bd.tcl configures it and the
.hwh lists it (ip_dict parameters, lower case as PYNQ reads them): it reads the buffer's bytes
little-endian into beats of that width, and the encoder's axis_to_pixels takes pixel k of a beat
from bits 32k .. 32k+23; both are written out here, not imported from the driver."""
from __future__ import annotations

import numpy as np

# The Vitis HLS s_axilite register map of the encoder's `control` bundle, written out here as the
# tool documents it (UG1399, and the xpbdcae_encoder_hw.h it generates), not imported from the
# driver: a driver that writes other bits or offsets fails against these.
CTRL = 0x00                     # control: bit 0 ap_start, 1 ap_done, 2 ap_idle, 3 ap_ready,
AP_START, AP_DONE, AP_IDLE, AP_READY, AP_CONTINUE, AUTO_RESTART = 0x01, 0x02, 0x04, 0x08, 0x10, 0x80
PARAMS_LO, PARAMS_HI = 0x10, 0x14   # the 64-bit m_axi offset of `params` (0x18 reserved)
MODE = 0x1c                     # the scalar `mode`: 1 load the RAM layers, then run; 0 run
CONTROL_REGISTERS = {           # as PYNQ's ip_dict lists the .hwh's registers
    "CTRL": {"address_offset": 0x00}, "GIER": {"address_offset": 0x04}, "IP_IER": {"address_offset": 0x08},
    "IP_ISR": {"address_offset": 0x0c}, "params_1": {"address_offset": 0x10}, "params_2": {"address_offset": 0x14},
    "mode": {"address_offset": 0x1c}}

MAX_DMA_BYTES = (1 << 26) - 1          # the 26-bit length register of vivado/build_bd.tcl
_next_address = [0x1000_0000]
BUFFERS: dict[int, "FakeBuffer"] = {}  # physical address -> buffer: what the fabric's m_axi reads


class FakeBuffer(np.ndarray):
    physical_address: int
    flushes: int

    def flush(self):
        self.flushes += 1

    def invalidate(self):
        pass

    def freebuffer(self):
        pass


def allocate(shape, dtype="u4", target=None, **kwargs):
    buf = np.zeros(shape, dtype=dtype).view(FakeBuffer)
    buf.physical_address = _next_address[0]
    buf.flushes = 0
    _next_address[0] += -(-buf.nbytes // 4096) * 4096
    BUFFERS[buf.physical_address] = buf
    return buf


class FakeEncoderIp:
    def __init__(self, with_params: bool = False):
        self.ctrl = AP_IDLE
        self.writes: list[int] = []       # values written to CTRL
        self.log: list[tuple[int, int]] = []   # (offset, value) of every write
        self.regs = {PARAMS_LO: 0, PARAMS_HI: 0, MODE: 0}
        self.with_params = with_params    # the IP has the params / mode arguments
        self.holding_done = False         # ap_ctrl_chain: done held until ap_continue

    def read(self, offset=0, length=4):
        value = self.ctrl
        if offset == 0:
            self.ctrl &= ~AP_DONE             # clear on read
        return value

    def write(self, offset, value):
        """Vitis HLS control register: writing 1 to ap_start starts (a 0 does nothing; the block
        clears it after a frame unless auto_restart is set); auto_restart is read/write; with
        ap_ctrl_chain the block's ap_continue is auto_restart or a written ap_continue."""
        self.log.append((offset, value))
        if offset != CTRL:
            assert self.with_params and offset in self.regs, \
                f"write to 0x{offset:x}: this IP's registers are 0x00{', 0x10, 0x14, 0x1c' if self.with_params else ''}"
            self.regs[offset] = value & 0xFFFF_FFFF
            return
        self.writes.append(value)
        if value & AP_CONTINUE:
            self.holding_done = False
        if value & AP_START:
            self.ctrl |= AP_START
        self.ctrl = (self.ctrl & ~AUTO_RESTART) | (value & AUTO_RESTART)

    @property
    def running(self):
        return bool(self.ctrl & AP_START)

    def frame_done(self):
        self.ctrl |= AP_DONE
        self.holding_done = not self.ctrl & AUTO_RESTART      # auto_restart continues by itself
        if not self.ctrl & AUTO_RESTART:
            self.ctrl &= ~AP_START


class FakeChannel:
    def __init__(self, dma, name):
        self.dma, self.name = dma, name
        self.active = None                # (array, nbytes)
        self.transferred = 0
        self.failed = False

    @property
    def running(self):
        return True

    @property
    def idle(self):
        self.dma.pump()
        return self.active is None

    @property
    def error(self):
        return self.failed

    def transfer(self, array, start=0, nbytes=0):
        if self.active is not None:
            raise RuntimeError("DMA channel not idle")
        assert isinstance(array, FakeBuffer), f"{self.name}: not a contiguous (allocate) buffer"
        assert array.flags["C_CONTIGUOUS"]
        if nbytes == 0:
            nbytes = array.nbytes - start
        if nbytes > MAX_DMA_BYTES:
            raise ValueError(f"Transfer size is {nbytes} bytes, which exceeds the maximum DMA buffer size")
        align = self.dma.mm2s_bytes if self.name == "sendchannel" else 4     # no DRE: the memory-map width
        if (array.physical_address + start) % align:
            raise RuntimeError("DMA does not support unaligned transfers")
        self.active = (array, nbytes)
        if self.name == "sendchannel":
            self.dma.sent.append(bytes(np.asarray(array).view(np.uint8).reshape(-1)[start:start + nbytes]))
        self.dma.pump()

    def wait(self):
        if self.active is not None:       # the real wait() would spin for ever here
            raise AssertionError(f"{self.name}.wait() called on a busy channel: it would never return")


def axis_pixels(data: bytes, beat_pixels: int, height: int, width: int) -> np.ndarray:
    """What pixels_in receives from an MM2S transfer of `data`: beats of 32 x beat_pixels bits, byte
    i of a beat in bits 8i+7:8i (AXI is little-endian), pixel k of a beat in bits 32k+23:32k with
    bits 32k+31:32k+24 zero -> uint8 (H, W, 3)."""
    beat_bytes = 4 * beat_pixels
    assert len(data) % beat_bytes == 0, f"{len(data)} bytes are not whole {8 * beat_bytes}-bit beats"
    out = np.zeros((height * width, 3), np.uint8)
    for b in range(len(data) // beat_bytes):
        beat = int.from_bytes(data[b * beat_bytes:(b + 1) * beat_bytes], "little")
        for k in range(beat_pixels):
            word = (beat >> (32 * k)) & 0xFFFF_FFFF
            assert not word >> 24, f"beat {b} pixel {k}: bits 31:24 of a pixel word must be zero"
            out[b * beat_pixels + k] = (word & 0xFF, (word >> 8) & 0xFF, (word >> 16) & 0xFF)
    return out.reshape(height, width, 3)


class FakeDma:
    def __init__(self, fabric, beat_pixels=1):
        self.fabric = fabric
        self.mm2s_bytes = 4 * beat_pixels     # c_m_axi_mm2s_data_width / 8 (= the stream's width here)
        self.beat_pixels = beat_pixels
        self.sent: list[bytes] = []           # the bytes of every MM2S transfer, as the DMA read them
        self.sendchannel = FakeChannel(self, "sendchannel")
        self.recvchannel = FakeChannel(self, "recvchannel")
        self.frames_run = 0
        self.queue: list[np.ndarray] = []     # frames the encoder took, answers not yet written

    def pump(self):
        f = self.fabric
        ip = f.encoder
        if not ip.running or f.stuck:
            return
        send = self.sendchannel.active
        if send is not None and len(self.queue) < 2 and not (ip.holding_done and self.queue):
            array, nbytes = send
            if nbytes != f.height * f.width * 4:
                return                        # a short or long frame: the encoder waits for more beats
            self.queue.append(f.run(axis_pixels(self.sent[-1], self.beat_pixels, f.height, f.width)))
            self.sendchannel.active, self.sendchannel.transferred = None, nbytes
        recv = self.recvchannel.active
        if recv is not None and self.queue and not ip.holding_done:
            array, nbytes = recv
            ints = self.queue.pop(0)
            if nbytes < ints.size * 4:        # TLAST comes after the buffer ends: S2MM error
                self.recvchannel.failed = True
                return
            np.asarray(array).view(np.int32)[: ints.size] = ints.astype(np.int32)
            self.recvchannel.active, self.recvchannel.transferred = None, ints.size * 4
            ip.frame_done()
            self.frames_run += 1


class FakeOverlay:
    """FakeOverlay(run, height, width): run(frame uint8 (H, W, 3)) -> the feature integers."""

    def __init__(self, run, height, width, ip_dict=None, stuck=False, load=None, param_words=0, beat_pixels=1,
                 dma_parameters=True):
        """load(image uint64): the fabric's m_axi reading the parameter image in a load run (the
        C-sim's set_params); param_words: the image's size the IP reads; beat_pixels: the pixels of
        one MM2S beat (the design's pixels_in); dma_parameters: the .hwh lists the DMA's parameters."""
        self.run_frame, self.height, self.width, self.stuck = run, height, width, stuck
        self.load, self.param_words, self.loads = load, param_words, 0
        dma = {"type": "xilinx.com:ip:axi_dma:7.1", "phys_addr": 0xA0010000}
        if dma_parameters:                    # as vivado/build_bd.tcl sets them (PYNQ's lower-case names)
            dma["parameters"] = {"c_include_sg": "0", "c_sg_length_width": "26", "c_include_mm2s": "1",
                                 "c_include_s2mm": "1", "c_include_mm2s_dre": "0",
                                 "c_m_axi_mm2s_data_width": str(32 * beat_pixels),
                                 "c_m_axis_mm2s_tdata_width": str(32 * beat_pixels),
                                 "c_s_axis_s2mm_tdata_width": "32"}
        self.ip_dict = ip_dict if ip_dict is not None else {
            "encoder": {"type": "xilinx.com:hls:pbdcae_encoder:1.0", "phys_addr": 0xA0000000,
                        "registers": CONTROL_REGISTERS},
            "dma": dma}
        self.encoder = FakeEncoderIp(with_params=load is not None)
        self.dma = FakeDma(self, beat_pixels)

    def run(self, frame):
        """One run of the block: the mode register as the run starts decides whether it loads."""
        ip = self.encoder
        if self.load is not None and ip.regs[MODE] == 1:
            addr = ip.regs[PARAMS_LO] | ip.regs[PARAMS_HI] << 32
            buf = BUFFERS.get(addr)
            assert buf is not None, f"params address 0x{addr:x} is no allocate() buffer"
            assert buf.flushes > 0, "the parameter image was not flushed from the CPU caches"
            image = np.asarray(buf).view(np.uint64)
            assert image.size == self.param_words, f"image of {image.size} words, the IP reads {self.param_words}"
            self.load(image.copy())
            self.loads += 1
        else:
            assert ip.regs[MODE] == 0, f"mode register {ip.regs[MODE]}: expected 0 (run) or 1 (load)"
        return self.run_frame(frame)
