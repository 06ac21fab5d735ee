"""One image file: read, relight its colour layers, write it exactly or refuse the loss.

- :mod:`relight.files.io`: OpenImageIO reads and writes (every part, channel types, windows, headers alone);
- :mod:`relight.files.exr`: the OpenEXR bindings where OIIO cannot be exact (32-bit ints, deep parts);
- :mod:`relight.files.stream`: a scanline EXR relit band by band;
- :mod:`relight.files.commit`: a file written atomically and durably, or not at all;
- :mod:`relight.files.metadata`, :mod:`relight.files.layers`, :mod:`relight.files.outputs`: what a header
  says, which layers are colour, what an output format holds;
- :mod:`relight.files.task` and :mod:`relight.files.pipeline`: the unit of work and one file's relight.
"""
