"""One file: OIIO and the OpenEXR bindings, parts, layers, metadata, headers, streaming, atomic commit."""
