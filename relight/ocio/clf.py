"""CLF files of a relight: OCIO's own writer, two flavours, ACES metadata, and an AMF snippet.

OCIO 2.6 writes the SMPTE ST 2136-1 form (``xmlns="http://www.smpte-ra.org/ns/2136-1/2024"``,
``compCLFversion="3"``). Readers that know only the Academy/ASC CLF v3 form (colour-clf-io, older
tools) refuse that namespace, so the ``academy`` flavour is the same document with no namespace and
``compCLFversion="3.0"`` (ElementTree, no text surgery). An ACES LMT carries ``Info/ACEStransformID``
and ``Info/ACESuserName`` (Academy S-2014-006), and :func:`amf_look_transform` writes the AMF
(S-2019-001) ``lookTransform`` element that references the LMT file by name and SHA-256.
"""

from __future__ import annotations

import base64
import hashlib
import re
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import UsageError, WriteError

CLF_FORMAT = "Academy/ASC Common LUT Format"
FLAVOURS = ("smpte", "academy")
AMF_NAMESPACE = "urn:ampas:aces:amf:v1.0"
#: ACES transform IDs of relight's LMTs (the AMF v1.0 schema's pattern for a look transform).
ACES_ID = "urn:ampas:aces:transformId:v1.5:LMT.relight.{name}.a1.v1"


def aces_transform_id(name: str) -> str:
    """The ``ACEStransformID`` of the LMT of look ``name`` (dots and dashes become ``_``)."""
    return ACES_ID.format(name=re.sub(r"[^A-Za-z0-9_]", "_", name))


def annotate(group, name: str, description: str, in_space: str, out_space: str | None = None, *, lmt=False):
    """Set a group's CLF metadata: name, a deterministic id (UUID5 of the name and the group's ops),
    description, descriptors, and for an LMT the ACES ``Info`` elements."""
    digest = _digest(group)
    md = group.getFormatMetadata()
    md.setName(name)
    md.setID(str(uuid.uuid5(uuid.NAMESPACE_URL, f"relight:{name}:{description}:{digest}")))
    md.addChildElement("Description", description)
    md.addChildElement("InputDescriptor", in_space)
    md.addChildElement("OutputDescriptor", out_space or in_space)
    if lmt:
        md.addChildElement("Info", "")
        info = list(md.getChildElements())[-1]
        info.addChildElement("ACEStransformID", aces_transform_id(name.removesuffix("_lmt")))
        info.addChildElement("ACESuserName", f"relight: {name.removesuffix('_lmt')}")
    return group


#: The significant digits of an op's values that its id digests: a transform computed on another CPU differs
#: in the 15th or 16th digit (float repr), which must not change the id; 9 digits are far below any visible
#: difference (the matrices are exact to about 1e-15).
ID_DIGITS = 9


def _digest(group) -> str:
    """The ops' values to :data:`ID_DIGITS` significant digits: the id changes when the transform does."""
    parts = []
    for t in group:
        values = t.getMatrix() if hasattr(t, "getMatrix") else (t.getData() if hasattr(t, "getData") else ())
        parts.append(f"{type(t).__name__}:{','.join(_rounded(v) for v in values)}")
    return hashlib.blake2b(";".join(parts).encode(), digest_size=16).hexdigest()


def _rounded(value) -> str:
    text = f"{float(value):.{ID_DIGITS}g}"
    return "0" if float(text) == 0 else text  # -0 and 0 are one value


def matrix_group(m: np.ndarray, name: str, description: str, descriptor: str, *, lmt: bool = False):
    """A GroupTransform holding one exact MatrixTransform (3x3 padded to 4x4) with CLF metadata."""
    import PyOpenColorIO as ocio

    group = ocio.GroupTransform()
    group.appendTransform(matrix_transform(m))
    return annotate(group, name, description, descriptor, lmt=lmt)


def matrix_transform(m: np.ndarray):
    import PyOpenColorIO as ocio

    m44 = np.eye(4)
    m44[:3, :3] = m
    return ocio.MatrixTransform(matrix=[float(v) for v in m44.ravel()])


def clf_text(group, config, flavour: str = "smpte") -> str:
    """The CLF document of ``group`` in the chosen flavour (see the module doc)."""
    if flavour not in FLAVOURS:
        raise UsageError(f"unknown CLF flavour {flavour!r}: {' or '.join(FLAVOURS)}")
    text = group.write(formatName=CLF_FORMAT, config=config)
    if flavour == "smpte":
        return text
    root = ET.fromstring(text)
    for element in root.iter():
        element.tag = element.tag.rsplit("}", 1)[-1]  # the Academy form has no namespace
    root.set("compCLFversion", "3.0")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_text(path: Path, text: str) -> Path:
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise WriteError(f"{path}: cannot write: {exc.strerror or exc}") from exc
    return path


def amf_look_transform(lmt_path: Path, name: str, description: str) -> str:
    """An AMF ``aces:lookTransform`` element (not applied) that references the LMT file ``lmt_path``.

    Paste it into an AMF's ``aces:pipeline`` (after the ``inputTransform``, before the
    ``outputTransform``); the hash is the file's SHA-256, base64 as the schema's ``hashType`` wants.
    """
    digest = base64.b64encode(hashlib.sha256(Path(lmt_path).read_bytes()).digest()).decode()
    ET.register_namespace("aces", AMF_NAMESPACE)
    look = ET.Element(f"{{{AMF_NAMESPACE}}}lookTransform", {"applied": "false"})
    ET.SubElement(look, f"{{{AMF_NAMESPACE}}}description").text = f"{name}: {description}"
    hashed = ET.SubElement(look, f"{{{AMF_NAMESPACE}}}hash")
    hashed.set("algorithm", "http://www.w3.org/2001/04/xmlenc#sha256")
    hashed.text = digest
    ET.SubElement(look, f"{{{AMF_NAMESPACE}}}file").text = Path(lmt_path).name
    ET.indent(look, space="    ")
    comment = f"<!-- AMF lookTransform of relight's LMT {name} ({aces_transform_id(name)}) -->\n"
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + comment + ET.tostring(look, encoding="unicode") + "\n"
