"""The page's Save: the current section's outputs as the command line writes them, zipped, with its curves.

Each curve's markups file is named after the curve as the page lists it ("Curve 2" -> curve-2.mrk.json),
whatever its place in the list or the section type.
"""

from __future__ import annotations

import dataclasses
import io
import os
import re
import tempfile
import zipfile

from CurvedSectionsLib.files import FileIO
from CurvedSectionsLib.files.Outputs import writeSectionFolder
from CurvedSectionsLib.mrml import MrmlAdapters as mrml

ZIP_FOLDER = "curved-section"


def curveFileNames(curveNames) -> list[str]:
    """A markups file name per curve, from its name (lower case, runs of other characters as '-'); a name met
    again gets -2, -3 ...; a name with no letter or digit is 'curve'."""
    names, taken = [], set()
    for curveName in curveNames:
        stem = re.sub(r"[^a-z0-9]+", "-", str(curveName).lower()).strip("-") or "curve"
        candidate, count = stem, 1
        while candidate in taken:
            count += 1
            candidate = f"{stem}-{count}"
        taken.add(candidate)
        names.append(f"{candidate}.mrk.json")
    return names


def sectionZip(result, volumeNode, curveNodes, parameters) -> bytes:
    """Zip bytes: writeSectionFolder's files for result, and the curves, under ZIP_FOLDER/."""
    curveFiles = curveFileNames(mrml.nodeName(node) for node in curveNodes)
    extra = {"inputs": {"volume": mrml.nodeName(volumeNode),
                        "curves": [{"name": mrml.nodeName(node), "file": fileName}
                                   for node, fileName in zip(curveNodes, curveFiles)]},
             "webApp": {"parameters": dataclasses.asdict(parameters)}}
    with tempfile.TemporaryDirectory(prefix="curved-sections-web-") as temporaryDir:
        folder = os.path.join(temporaryDir, "section")
        writeSectionFolder(folder, result, extra)
        for node, fileName in zip(curveNodes, curveFiles):
            FileIO.writeCurve(os.path.join(folder, fileName), node)
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for fileName in sorted(os.listdir(folder)):
                archive.write(os.path.join(folder, fileName), f"{ZIP_FOLDER}/{fileName}")
    return buffer.getvalue()
