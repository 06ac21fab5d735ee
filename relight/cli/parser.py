"""Every argparse table of the ``relight`` command, and the one ``r,g,b`` argument type.

Building the parser imports only the command modules of this package, which import nothing heavy at
module level: ``relight --help`` stays instant. Each subcommand's ``run`` is a function of
:mod:`relight.cli` that turns the parsed arguments into a call of a front's plain function.
"""

from __future__ import annotations

import argparse

from .argtypes import Parser, rgb_triple
from .bench import cmd_bench
from .example import cmd_example
from .files import cmd_apply, cmd_info
from .light import cmd_light
from .listings import cmd_coefficients, cmd_illuminants, cmd_methods
from .ocio import cmd_export, cmd_shots, cmd_spaces
from .scenes import cmd_radiosity, cmd_render
from .serve import HELP as SERVE_HELP
from .serve import cmd_serve

DEBUG_HELP = "show the traceback of an error"
CONFIG_HELP = (
    "an OCIO config: a file, an .ocioz or an ocio:// URI (default: $OCIO when set, else OCIO's built-in studio config)"
)
LAYERS_HELP = (
    "relight exactly these layers: comma-separated glob patterns matched against layer names (rgba for "
    "R, G, B; diffuse for diffuse.R/G/B) and part names; overrides the layer policy (see `relight info`)"
)
SKIP_LAYERS_HELP = "treat these layers as data, copied bit for bit (patterns as --layers), e.g. 'crypto*,P'"


def _bilinear_controls(p, prefix: str = "") -> None:
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=rgb_triple, help=f"{prefix}energy transferred to r,g,b (section 6)")
    control.add_argument("--blend", type=float, help=f"{prefix}0 = classical, 1 = native coefficients")


def _coefficients(sub) -> None:
    p = sub.add_parser("coefficients", help="print the 27 bilinear coefficients of a working space")
    p.add_argument(
        "--space",
        default="lin_rec709",
        help="working space of the OCIO config, or a preset (iso_rgb_rr5227, classical); default lin_rec709",
    )
    p.add_argument("--cmfs", default="1931", help="CIE observer: 1931 (2°, default), 1964 (10°), 2015 (2°)")
    p.add_argument(
        "--white",
        default="D65",
        help="white whose SPD weights the inner products: D65 "
        "(default; the white of the config's spaces) or E (the paper's unweighted form)",
    )
    p.add_argument("--config", help=CONFIG_HELP)
    control = p.add_mutually_exclusive_group()
    control.add_argument("--alpha", type=rgb_triple, help="energy transferred to r,g,b (section 6), e.g. 0,0,1")
    control.add_argument("--blend", type=float, help="0 = classical product, 1 = these coefficients")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print the coefficients as JSON")
    out.add_argument("--compare", metavar="OTHER", help="entry-by-entry table against another space or preset")
    p.set_defaults(run=cmd_coefficients)


def _apply(sub) -> None:
    p = sub.add_parser(
        "apply",
        help="relight image files from one illuminant to another",
        description="Relight one file, several files into a folder, or a frame sequence (shot.####.exr).",
        epilog="exit status: 0 ok, 1 a file failed, 2 a usage error. Patterns (fileseq): shot.####.exr, shot.@@@@.exr, "
        "shot.%%04d.exr, shot.$F4.exr, tex.<UDIM>.exr (the frame number, zero-padded to the number of #; negative "
        "frames as shot.-002.exr); without --frames a pattern means the frames on disk.",
    )
    p.add_argument("inputs", nargs="+", metavar="input", help="image file (EXR, HDR, TIFF, PNG, JPEG) or frame pattern")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output file; with several inputs a folder (ending in /) or an output frame pattern",
    )
    p.add_argument(
        "--frames", help="frames of an input pattern (fileseq ranges): 1001-1100, 1001-1100x2, 1,5,7-9; --frames=-2-9"
    )
    p.add_argument(
        "--from",
        dest="source",
        required=True,
        help="old illuminant: r,g,b, a name, 3200K, SPD CSV, map; or measured on the first input: chart, "
        "region:X,Y,W,H, estimate[:METHOD] (see `relight light`)",
    )
    p.add_argument("--to", dest="target", required=True, help="new illuminant, same forms as --from")
    p.add_argument("--space", default="lin_rec709", help="working space (default lin_rec709)")
    p.add_argument("--input-space", help="the file's colour space (default: from its metadata)")
    p.add_argument("--method", default="bilinear", help="see `relight methods` (default bilinear)")
    p.add_argument("--coefficients", help="bilinear coefficients preset, e.g. iso_rgb_rr5227 (default: computed)")
    p.add_argument("--config", help=CONFIG_HELP)
    _bilinear_controls(p, "bilinear: ")
    p.add_argument(
        "--negative",
        default="keep",
        choices=("keep", "clamp", "soft-clip"),
        help="negative channels of the relit pixels: keep (default, the operators' own), clamp to 0, soft-clip",
    )
    _layer_options(p)
    p.add_argument(
        "--allow-loss",
        action="append",
        metavar="KINDS",
        help="accept an output that loses data, and report it: alpha, channels, clip, compression (a lossy "
        "--compression), overflow (half values past 65504), quantise, or all (comma-separated); without it "
        "such an output (HDR into PNG/JPEG, ...) "
        "is refused",
    )
    p.add_argument(
        "--compression",
        metavar="NAME",
        help="EXR output compression, as oiiotool's: none, rle, zips, zip, piz, pxr24, b44, b44a, dwaa[:level], "
        "dwab[:level], htj2k (default: the input's; zip when the input's is lossy: b44, b44a, dwaa, dwab); a "
        "lossy one needs --allow-loss compression",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument("--skip-existing", action="store_true", help="leave frames whose output exists (counted skipped)")
    p.add_argument("-j", "--jobs", type=int, default=1, help="frames relit in parallel processes (0: one per core)")
    p.add_argument("--fail-fast", action="store_true", help="stop a batch at the first failed frame")
    p.add_argument(
        "--scheduler",
        metavar="dask|ADDRESS",
        help="run the frames on Dask: 'dask' starts a local cluster of --jobs workers, tcp://HOST:8786 uses a "
        "running scheduler (needs relight[dask])",
    )
    p.add_argument(
        "--no-manifest",
        action="store_true",
        help="keep no .relight-manifest.jsonl in a batch's output folder (by default a rerun skips the "
        "frames it has done with the same parameters and unchanged input)",
    )
    p.add_argument(
        "--no-fsync",
        action="store_true",
        help="for scratch outputs: rename each output into place without syncing it to disk first (a crash "
        "may then lose outputs reported written; they are never left half-written)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, only errors and the summary")
    p.add_argument("-v", "--verbose", action="store_true", help="say what was detected and planned")
    p.set_defaults(run=cmd_apply)


def _layer_options(p) -> None:
    p.add_argument("--layers", action="append", metavar="PATTERNS", help=LAYERS_HELP)
    p.add_argument("--skip-layers", action="append", metavar="PATTERNS", help=SKIP_LAYERS_HELP)


def _light(sub) -> None:
    p = sub.add_parser(
        "light",
        help="measure the light of a plate: from a ColorChecker, a neutral region or the image itself",
        description="Prints the light of IMAGE in the working space (r,g,b with Y = 1, xy, CCT, Duv): from a "
        "ColorChecker Classic found in it (OpenCV mcc), from a neutral region, or estimated from the image "
        "(grey-world, shades-of-grey, grey-edge, white-patch, bright-pixels). `relight apply --from chart` "
        "(region:X,Y,W,H, estimate[:METHOD]) relights with it. See docs/light.md.",
        epilog="exit status: 0 ok, 1 no chart found, a region outside the image or of non-finite pixels, an "
        "unreadable file; 2 a usage error",
    )
    p.add_argument("input", help="image file (EXR, HDR, TIFF, PNG, JPEG)")
    how = p.add_mutually_exclusive_group(required=True)
    how.add_argument("--chart", action="store_true", help="find a ColorChecker Classic and read its neutral row")
    how.add_argument("--region", metavar="X,Y,W,H", help="a neutral region, in pixels of the data window")
    how.add_argument(
        "--estimate",
        nargs="?",
        const="",
        metavar="METHOD",
        help="estimate from the image: grey-world, shades-of-grey, grey-edge (default), white-patch, bright-pixels",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (rgb, xy, cct, duv, source, details)")
    p.add_argument("--sheet", metavar="PNG", help="also draw the plate with the chart or region outlined")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --sheet")
    p.add_argument("--space", default="lin_rec709", help="working space of the light (default lin_rec709)")
    p.add_argument("--input-space", help="the file's colour space (default: from its metadata)")
    p.add_argument("--part", type=int, metavar="N", help="the part (subimage) to read (default: the first with colour)")
    p.add_argument("--layer", metavar="PREFIX", help="its colour layer (diffuse.; '' for the plain R, G, B)")
    p.add_argument("--config", help=CONFIG_HELP)
    p.set_defaults(run=cmd_light)


def _info_and_listings(sub) -> None:
    p = sub.add_parser(
        "info",
        help="show an image's parts, MIP levels, channels, colour space and which layers would be relit",
        description="Reads the headers only (no pixel is decoded). For each part: its size and MIP levels, "
        "channels and types, the colour space and why, and the layer policy's decision for each layer.",
    )
    p.add_argument("input")
    p.add_argument("--input-space", help=argparse.SUPPRESS)
    p.add_argument("--config", help=CONFIG_HELP + "; the file's space is looked up in it, by name or by primaries")
    _layer_options(p)
    p.set_defaults(run=cmd_info)
    sub.add_parser("methods", help="list the relight methods and what each needs").set_defaults(run=cmd_methods)
    sub.add_parser("illuminants", help="list the illuminant names").set_defaults(run=cmd_illuminants)


def _example(sub) -> None:
    from ..example import DEFAULT_DIR, EXR_NAME, SHEET_NAME, SOURCE, TARGET, triple_text  # constants only

    source, target = triple_text(SOURCE), triple_text(TARGET)
    p = sub.add_parser(
        "example",
        help="relight the bundled HDR photograph from blue sky to yellow and write a comparison sheet",
        description="Relight the bundled photograph (OpenEXR sample MtTamWest, BSD-3-Clause) from blue sky "
        f"{source} to yellow {target} (paper, section 7.2): writes DIR/{EXR_NAME} "
        f"(as `relight apply` would) and DIR/{SHEET_NAME} (original | classical | bilinear | CAT16 | "
        "ΔE00 bilinear vs classical).",
    )
    p.add_argument(
        "-o",
        "--output",
        default=DEFAULT_DIR,
        metavar="DIR",
        help=f"output folder (default ./{DEFAULT_DIR})",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing outputs in DIR")
    p.add_argument(
        "--panel-width",
        type=int,
        default=None,
        metavar="PX",
        help="width of each sheet panel in pixels (default: the image's, 607)",
    )
    p.set_defaults(run=cmd_example)


def _ocio(sub) -> None:
    p = sub.add_parser(
        "ocio", help="export relights as OCIO looks and CLF files (per shot too); list a config's working spaces"
    )
    osub = p.add_subparsers(dest="ocio_command", required=True, parser_class=type(p))

    e = osub.add_parser(
        "export",
        help="write CLF files, ACES LMTs and an OCIO config (or a fragment to merge) with one Look per relight",
        description="Each relight is one exact 3x3 matrix in its working space (a per-pixel method needs --bake). "
        "Repeat --from/--to (and --name) for several relights in one config, or list them in a --preset "
        "JSON/YAML file. By default the config is written whole and self-contained (the files it references "
        "copied beside it); --fragment writes a piece to merge into it, --clf-only the CLFs alone.",
    )
    e.add_argument("--from", dest="source", action="append", help="old illuminant: r,g,b, a name, 3200K, SPD CSV")
    e.add_argument("--to", dest="target", action="append", help="new illuminant, same forms as --from")
    e.add_argument("--space", default="lin_rec709", help="working space (default lin_rec709)")
    e.add_argument("--method", default="bilinear", help="see `relight methods` (default bilinear)")
    e.add_argument("--coefficients", help="bilinear coefficients preset, e.g. iso_rgb_rr5227 (default: computed)")
    _bilinear_controls(e, "bilinear: ")
    e.add_argument("--name", action="append", help="look name (letters, digits, _ . -), one per --from/--to")
    e.add_argument("--preset", help="a JSON or YAML list of relights: {from, to, space, method, name, ...}")
    e.add_argument(
        "--plate",
        metavar="IMAGE",
        help="the image a --from chart, region:X,Y,W,H or estimate[:METHOD] is measured on (chart-fit: fitted on "
        "its chart)",
    )
    e.add_argument("--preview-view", action="store_true", help="add a view per look to the default display")
    _ocio_export_options(e, OCIO_EXTEND_HELP)
    e.set_defaults(run=cmd_export)

    t = osub.add_parser(
        "shots",
        help="per-shot relights: one Look on ${SHOT}_relight.clf, one CLF per shot of a CSV or YAML table",
        description="TABLE: CSV with the header shot,from,to[,method,coefficients,alpha,blend], or YAML "
        "(sh010: {from: D65, to: A}, or a list of {shot: ..., from: ..., to: ...}). Writes shots/<shot>_relight.clf "
        "per shot, shots/default_relight.clf (the identity) and a config whose look is chosen by $SHOT.",
    )
    t.add_argument("table", help="the shot table (CSV or YAML)")
    t.add_argument("--space", default="lin_rec709", help="the look's working space, every shot's (default lin_rec709)")
    t.add_argument("--method", help="default method of the rows (default bilinear)")
    t.add_argument("--coefficients", help="default bilinear coefficients preset of the rows")
    t.add_argument("--name", default="shot_relight", help="the look's name (default shot_relight)")
    _ocio_export_options(t, OCIO_EXTEND_HELP)
    t.set_defaults(run=cmd_shots)

    s = osub.add_parser("spaces", help="list a config's working spaces, roles, XYZ routes and RGB->XYZ matrices")
    s.add_argument("--config", help=CONFIG_HELP)
    s.add_argument("--primaries", metavar="SPACE=PRIMARIES", help=PRIMARIES_HELP)
    s.add_argument("--json", action="store_true", help="print JSON")
    s.set_defaults(run=cmd_spaces)


OCIO_EXTEND_HELP = (
    "the OCIO config to extend: a file, an .ocioz or an ocio:// URI (default: $OCIO when set, else the built-in "
    "studio config for OCIO 2.1)"
)
PRIMARIES_HELP = (
    "for a config with no route to CIE XYZ: a linear space's primaries, SPACE=NAME (a colour-science colourspace, "
    "e.g. 'lnf=ITU-R BT.709'), SPACE=xr,yr,xg,yg,xb,yb[,xw,yw] or SPACE=<9 numbers of its RGB->XYZ matrix>"
)


def _ocio_export_options(p, config_help: str) -> None:
    p.add_argument("--config", help=config_help)
    p.add_argument("--primaries", metavar="SPACE=PRIMARIES", help=PRIMARIES_HELP + "; the written config keeps it")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--fragment",
        action="store_true",
        help="write a fragment instead of the whole config: the CLFs, looks.yaml, relight_looks.ocio and "
        "merge.ociom for `ociomergeconfigs merge.ociom --out merged.ocio` (OCIO >= 2.5)",
    )
    mode.add_argument("--clf-only", action="store_true", help="write the CLF files (and AMF snippets) only")
    p.add_argument(
        "--clf-search-path",
        metavar="PATH",
        help="--fragment: where the merged config finds the CLFs (default: the output folder, absolute)",
    )
    p.add_argument(
        "--clf-flavour",
        choices=("smpte", "academy"),
        default="smpte",
        help="smpte: SMPTE ST 2136-1 (OCIO's writer, default); academy: the Academy/ASC CLF v3 form (no namespace)",
    )
    p.add_argument(
        "--bake",
        action="store_true",
        help="bake a per-pixel method (spectral:smits1999) into a LUT; its error against relight apply is printed",
    )
    p.add_argument("--bake-size", type=int, default=65, help="3D LUT points per side of a log-shaped bake (default 65)")
    p.add_argument(
        "--bake-layout",
        choices=("auto", "cone", "log"),
        default="auto",
        help="auto: measure the layouts the method allows and keep the better (default); cone: exact for "
        "spectral:smits1999; log: a log2 shaper into a 3D LUT, for any per-pixel method",
    )
    p.add_argument("--no-archive", action="store_true", help="do not write the .ocioz archive")
    p.add_argument("--overwrite", action="store_true", help="write into a non-empty output folder")
    p.add_argument("-o", "--output", required=True, help="output folder")


def _scene_options(p, default_scene: str) -> None:
    p.add_argument("scene", nargs="?", default=default_scene, choices=("cornell", "lounge"))
    p.add_argument("-o", "--output", required=True, help="EXR to write (the chosen method's image)")
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.add_argument(
        "--method",
        default="bilinear",
        choices=("classical", "bilinear", "spectral", "adaptive"),
        help="the image written; adaptive: the cheapest spectral model within --tolerance (default bilinear)",
    )
    p.add_argument("--tolerance", type=float, default=1.0, help="adaptive: max dE00 to the full model (default 1)")
    p.add_argument("--space", default="lin_rec709", help="working space of inputs, coefficients and dE00, or a preset")
    p.add_argument("--alpha", type=rgb_triple, help="transfer to r,g,b (section 6), e.g. 0,0,1 for fig. 6")
    p.add_argument("--bands", type=int, default=76, help="equal bands of the spectral image (1..76; 76: the reference)")
    p.add_argument("-v", "--verbose", action="store_true", help="adaptive: the model chosen, its errors and cost")
    p.add_argument("--sheet", help="also write the classical | bilinear | spectral | dE00 sheet to this PNG")
    p.add_argument("--width", type=int, default=400)
    p.add_argument("--height", type=int, default=400)
    p.add_argument("-q", "--quiet", action="store_true", help="no progress, only the statistics and errors")


def _scenes(sub) -> None:
    p = sub.add_parser("render", help="direct lighting of the Cornell box with shadows (paper fig. 4)")
    _scene_options(p, "cornell")
    p.add_argument("--light", default="white", choices=("white", "cyan", "cornell"))
    p.add_argument("--light-samples", type=int, default=4, help="area-light samples per side (default 4)")
    p.set_defaults(run=cmd_render)

    p = sub.add_parser("radiosity", help="progressive radiosity, classical vs bilinear vs spectral (fig. 5)")
    _scene_options(p, "lounge")
    p.add_argument("--light", default=None, choices=("white", "cyan", "cornell"))
    p.add_argument("--mesh", type=float, help="initial patch size in scene units (cornell mm, lounge m)")
    p.add_argument("--tol", type=float, default=1.0, help="subdivision tolerance on direct irradiance (default 1)")
    p.add_argument("--threshold", type=float, default=1e-4, help="stop when unshot power < this x emitted")
    p.add_argument("--form-factors", default="hemicube", choices=("hemicube", "analytic"))
    p.set_defaults(run=cmd_radiosity)


def _bench(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="speed against accuracy of every method, and where each breaks down (JSON, CSV, PNG)",
        description="Accuracy against spectral ground truth on evaluation data only (reflection and relighting; "
        "SPDs known and RGB only; per evaluation set and light family), speed on a 4K image, a stability study "
        "and the speed/error chart of both modes. Needs matplotlib (relight[bench]).",
    )
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for bench.json, *.csv, *.png")
    p.add_argument("--quick", action="store_true", help="small image, five lights, two sets (under a minute)")
    p.add_argument(
        "--stability-only",
        action="store_true",
        help="only the stability study and the hard-light study (method x light class x working space: refused, "
        "warned, gain > 100, white not mapped, identity, round trip), a couple of minutes",
    )
    p.set_defaults(run=cmd_bench)


def _serve(sub) -> None:
    # A pass-through: `relight serve ARGS...` is relight_server.cli.main(ARGS), --help included (see serve.py).
    p = sub.add_parser("serve", help=SERVE_HELP, add_help=False)
    p.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    p.set_defaults(run=cmd_serve)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="relight",
        description="Colour reflection and relighting with bilinear colour operators.",
        epilog="exit status: 0 ok, 1 failure (a file could not be read or written), 2 usage error",
    )
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in (_coefficients, _apply, _light, _info_and_listings, _example, _ocio, _scenes, _bench, _serve):
        add(sub)
    for name, command in sub.choices.items():  # --debug before or after the subcommand
        if name != "serve":  # its arguments are the service's own
            command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    return parser
