"""pbdcae_gen: PB-DCAE model, training, export to Vitis HLS C++, and CLI.

Submodules that need torch (model, checkpoint, export) import it themselves, so
the hardware side (hls_project, csim, folding) works from a bundle without torch.
"""
__version__ = "0.1.0"
