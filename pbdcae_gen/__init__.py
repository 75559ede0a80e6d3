"""pbdcae_gen: PB-DCAE model, training, export to Vitis HLS C++, and CLI.

Subpackages by concern: common, data, vision, motion, runtime, hls, synth.
Modules that need torch (vision.model, vision.checkpoint, ...) import it
themselves, so the hardware side (hls.*) works from a bundle without torch.
"""
__version__ = "0.1.0"
