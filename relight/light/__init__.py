"""The old light measured from the plate: a colour chart, a neutral region, or the image itself."""
