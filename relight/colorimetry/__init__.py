"""Colorimetry: working spaces, stated primaries, illuminants, and the one light check every entry point uses."""
