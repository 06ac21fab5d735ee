"""Make the checked-in OCIO config of useful relights: ``python ocio_configs/make_configs.py [-o DIR]``.

Writes ``relight_looks/`` (config.ocio plus one CLF, one ACES LMT CLF and its AMF snippet per look) beside this script
unless ``-o`` names another folder. The output is deterministic (no timestamps; CLF ids are UUID5 of
the name and matrix), so tests/test_ocio.py regenerates it and compares. The ``.ocioz`` archive is not
checked in (zip entries carry times); ``relight ocio export --preset ocio_configs/relights.yaml`` makes one.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # this checkout's relight, whatever is installed
PRESET = HERE / "relights.yaml"
OUTPUT = HERE / "relight_looks"


def make(out_dir: Path = OUTPUT) -> list[Path]:
    from relight import ocio

    out_dir = Path(out_dir)
    if out_dir.exists():
        shutil.rmtree(out_dir)
    ex = ocio.build(ocio.load_preset(PRESET))
    return ocio.write(ex, out_dir, archive=False)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=OUTPUT, help=f"output folder (default {OUTPUT})")
    args = parser.parse_args(argv)
    for path in make(args.output):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
