"""Colour spaces, stated primaries, illuminants and the matching of a file's primaries to a config's spaces."""
