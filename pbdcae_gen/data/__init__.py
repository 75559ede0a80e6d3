"""Demonstration data: the HDF5 file format, importers, loader, preprocessing, data show/synth."""
