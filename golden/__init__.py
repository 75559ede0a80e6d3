"""Bit-exact numpy reference of the PB-DCAE encoder (no torch import)."""
from .bundle import Bundle, BundleError, Layer, read_bundle, write_bundle
from .encoder import FrameError, check_frame, features, run_encoder
from .lstm import LstmFileError, LstmRuntime

__all__ = ["Bundle", "BundleError", "Layer", "read_bundle", "write_bundle",
           "FrameError", "check_frame", "features", "run_encoder", "LstmFileError", "LstmRuntime"]
